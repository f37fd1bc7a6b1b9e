"""More ways to word each edit, for the instruction reader only.

The known instructions (``instructions.py``) say an adjustment in about ten templates and a
style in its list of words, so a reader trained on them alone learns those templates' words: a
wording near another edit's template reads as that edit. Animators also say what is wrong
("the hand is too low"), name the quality they want ("more height in the right hand"), ask
("can you ..."), say less of the opposite ("not so much crouching"), and name a style by who
walks that way or how they feel ("walk like a pensioner", "as if your legs were lead"). This
grammar writes those forms for every adjustment and style from a small vocabulary of its own,
so that what tells the edits apart is the direction, the body part or the style, not the
template. The network never trains on these strings: an edit follows the nearest known
instruction of the edit the reader reads (``understanding.KnownInstructions.follow``). A test
keeps them apart from the held-out and development phrasings.
"""

from __future__ import annotations

import functools
import itertools

from .instructions import _unique, asked_edit, default_amount

#: How a request is put around a verb phrase, a noun phrase, and a description of what is wrong.
_ASK = ("{}", "{} please", "please {}", "can you {}", "could you {}", "try to {}", "i want you to {}",
        "let's {}", "{} a bit", "{} a lot", "{} even more", "you should {}", "we need to {}")
_WANT = ("{}", "{} please", "i want {}", "give it {}", "it needs {}", "let's have {}", "i'd like {}", "go for {}")
_WRONG = ("{}", "{}, fix that", "{}, change it", "{}; correct it", "hmm, {}")

#: (kind, direction) -> (verb phrases, noun phrases, descriptions of what is wrong). {hand},
#: {arm}, {arms} and {leg} are filled with each side's words.
_WORDS: dict[tuple[str, int], tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    ("arm_raise", 1): (
        ("lift {arm} higher", "get {hand} up higher", "move {hand} up more", "bring {hand} up higher",
         "push {arm} up further", "hold {hand} up higher", "take {arm} up further", "raise {hand} up more",
         "have {hand} higher", "move {arm} further up", "get {arm} up more"),
        ("{hand} higher", "{arm} higher", "{hand} further up", "more height in {arm}", "a higher {arm}",
         "{arm} up more", "more lift in {arm}"),
        ("{hand} is too low", "{arm} is not high enough", "{hand} isn't up high enough", "{arm} hangs too low",
         "{hand} needs to be higher", "{arm} sits too low")),
    ("arm_raise", -1): (
        ("bring {hand} down more", "move {hand} down further", "get {arm} down lower", "drop {arm} lower",
         "put {hand} down lower", "take {arm} down further", "let {hand} come down more", "sink {arm} lower",
         "hold {hand} lower down", "move {arm} further down"),
        ("{hand} lower", "{arm} lower", "{hand} further down", "a lower {arm}", "{arm} down more",
         "less height in {arm}"),
        ("{hand} is too high", "{arm} is up too high", "{hand} sits too high", "{arm} needs to be lower",
         "{hand} is held too high")),
    ("speed", 1): (
        ("go quicker", "move more quickly", "play it quicker", "accelerate", "quicken it", "make it go faster",
         "raise the tempo", "increase the tempo", "up the tempo", "move at a faster clip", "step on it",
         "do it more quickly", "walk faster", "walk more quickly", "run it faster", "get it moving faster"),
        ("a faster tempo", "more speed", "a quicker rhythm", "higher speed", "quicker movement",
         "a faster pace", "faster steps", "a higher tempo"),
        ("it's too slow", "the motion is too slow", "this is not fast enough", "the timing drags",
         "it moves too slowly", "it feels slow", "the walk is too slow")),
    ("speed", -1): (
        ("go slower", "move more slowly", "play it slower", "decelerate", "calm the tempo", "make it go slower",
         "lower the tempo", "decrease the tempo", "bring the tempo down", "take more time", "don't rush it",
         "do it more slowly", "walk slower", "walk more slowly", "run it slower", "let it take longer"),
        ("a slower tempo", "less speed", "a slower rhythm", "lower speed", "slower movement",
         "a slower pace", "slower steps", "a lower tempo"),
        ("it's too fast", "the motion is too fast", "this is too quick", "the timing is rushed",
         "it moves too quickly", "it feels hurried", "the walk is too fast")),
    ("crouch", -1): (
        ("bend the knees further", "go down lower", "drop down lower", "squat lower", "sit lower in the legs",
         "lower the body more", "get lower", "crouch more", "bend the legs further", "dip the hips lower",
         "walk with bent knees", "walk in a crouch"),
        ("deeper knees", "a deeper crouch", "lower hips", "more crouching", "a lower squat", "more bend at the knees",
         "bent knees"),
        ("the hips are too high", "the legs are too straight", "it stands too tall", "not enough crouch",
         "the knees are too straight")),
    ("crouch", 1): (
        ("straighten up more", "stand more erect", "rise up taller", "unbend the knees", "get the hips higher",
         "stop crouching", "come up out of the crouch", "lift the body up taller", "walk upright",
         "walk with straight legs"),
        ("straighter legs", "a taller stance", "higher hips", "less crouching", "less bend at the knees",
         "not so much crouching", "straighter knees"),
        ("the knees are too bent", "it crouches too much", "the hips are too low", "too much crouching",
         "it is squatting too low")),
    ("lean", 1): (
        ("bend forward more", "lean further forward", "tip forward more", "pitch the torso forward",
         "bow the upper body forward", "curl the chest forward", "stoop more", "slump forward",
         "walk leaning forward", "walk bent forward"),
        ("more forward lean", "a forward tilt", "a more stooped torso", "more stoop", "a hunched back",
         "the chest further forward"),
        ("the torso is too upright", "it stands too straight", "not enough forward lean",
         "the back is too straight", "the chest is too far back")),
    ("lean", -1): (
        ("lean further back", "tilt back more", "tip backwards more", "pitch the torso back",
         "bend the upper body back", "sit back in the hips", "push the chest back", "arch the back",
         "walk leaning back", "walk tilted back"),
        ("more backward lean", "a backward tilt", "the torso further back", "a leaned-back posture",
         "less forward lean", "not so much leaning forward"),
        ("it leans forward too much", "the torso is tipped too far forward", "too much forward lean",
         "it is hunched over too much", "the chest is too far forward")),
    ("head_turn", 1): (
        ("turn to look left", "face left", "look leftward", "turn the face left", "glance over to the left",
         "look off to the left", "head to the left", "look toward the left side", "twist the neck left"),
        ("the head turned left", "eyes on the left", "a look to the left", "the face toward the left",
         "a left head turn"),
        ("the head faces too far right", "it looks too much to the right", "it should look left instead")),
    ("head_turn", -1): (
        ("turn to look right", "face right", "look rightward", "turn the face right", "glance over to the right",
         "look off to the right", "head to the right", "look toward the right side", "twist the neck right"),
        ("the head turned right", "eyes on the right", "a look to the right", "the face toward the right",
         "a right head turn"),
        ("the head faces too far left", "it looks too much to the left", "it should look right instead")),
    ("head_pitch", 1): (
        ("look upward more", "lift the face", "tilt the face up", "raise the head up", "point the chin up",
         "gaze up", "look up toward the ceiling", "tip the chin up", "walk looking up"),
        ("the chin higher", "the head up", "an upward gaze", "eyes up", "the head tilted up"),
        ("the head hangs too low", "it looks down too much", "the chin is too low", "the gaze is too low")),
    ("head_pitch", -1): (
        ("look downward more", "lower the face", "tilt the face down", "bow the head", "point the chin down",
         "gaze down", "look down toward the ground", "tip the chin down", "walk looking down"),
        ("the chin lower", "the head lowered", "a downward gaze", "eyes down", "the head tilted down"),
        ("the head is held too high", "it looks up too much", "the chin is too high", "the gaze is too high")),
    ("stance", 1): (
        ("put the feet further apart", "step wider", "open the legs wider", "widen the legs",
         "set the feet wider", "space the feet out more", "walk with the feet wider apart",
         "walk with a wide stance", "move the feet apart"),
        ("a wider base", "a wide stance", "more distance between the feet", "wider feet", "a broader base",
         "the feet wide apart"),
        ("the feet are too close together", "the stance is too narrow", "the legs are too close",
         "the feet are too near each other")),
    ("stance", -1): (
        ("put the feet closer together", "step narrower", "close the legs", "bring the legs together",
         "set the feet closer", "keep the feet in", "walk with the feet close together",
         "walk with a narrow stance", "move the feet together"),
        ("a narrower base", "a narrow stance", "less distance between the feet", "closer feet",
         "the feet close together"),
        ("the feet are too far apart", "the stance is too wide", "the legs are too far apart",
         "the feet are spread too much")),
    ("arm_swing", 1): (
        ("swing {arms} harder", "move {arms} more while walking", "let {arms} swing further",
         "throw {arms} forward and back more", "swing {arms} wider", "really swing {arms}",
         "walk swinging {arms} more", "get {arms} swinging more"),
        ("bigger swings of {arms}", "more movement in {arms}", "a fuller arm swing", "more arm movement",
         "livelier arms", "a wider arm swing"),
        ("{arms} barely swing", "{arms} are too stiff", "{arms} don't swing enough", "the arm swing is too small")),
    ("arm_swing", -1): (
        ("swing {arms} gentler", "move {arms} less while walking", "let {arms} swing less far",
         "keep {arms} quieter", "calm {arms} down", "barely swing {arms}", "walk swinging {arms} less",
         "hold {arms} still"),
        ("smaller swings of {arms}", "less movement in {arms}", "a smaller arm swing", "less arm movement",
         "quieter arms", "still arms"),
        ("{arms} swing too much", "{arms} flail around", "{arms} move too much", "the arm swing is too big")),
    ("kick_height", 1): (
        ("kick up higher", "get the kick higher", "bring {leg} up higher in the kick", "kick further up",
         "lift the kick more", "raise {leg} higher when kicking"),
        ("a kick that goes higher", "more height in the kick", "{leg} higher on the kick", "a taller kick"),
        ("the kick is too low", "the kick isn't high enough", "{leg} doesn't kick high enough")),
}
_SIDES = {"arm_raise": ("left", "right"), "arm_swing": ("left", "right", "both"), "kick_height": ("left", "right")}
_FILL = {"left": dict(hand="the left hand", arm="the left arm", arms="the left arm", leg="the left leg"),
         "right": dict(hand="the right hand", arm="the right arm", arms="the right arm", leg="the right leg"),
         "both": dict(arms="the arms"), "": {}}


#: style -> (who walks that way, adjectives, adverbs, "as if ..." clauses), in words of this list's own.
_STYLES: dict[str, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {
    "old": (("a pensioner", "a retiree", "an old woman", "an old man", "an elderly gentleman",
             "someone in their eighties", "an old lady with a cane"),
            ("geriatric", "aged", "elderly", "doddering", "feeble", "infirm"),
            ("feebly", "unsteadily, like the very old", "carefully, with old bones"),
            ("your hips ache with age", "you need a walking stick", "you were eighty")),
    "tired": (("a night-shift worker at dawn", "someone who hasn't slept in days", "a soldier after a long march",
               "a worn-out office worker"),
              ("spent", "wiped out", "bone-tired", "run-down", "lethargic", "listless", "exhausted-looking"),
              ("lethargically", "listlessly", "limply", "heavily, worn down"),
              ("you can barely keep going", "your legs were made of lead", "you worked a double shift",
               "you were running on empty")),
    "masculine": (("a bodybuilder", "a cowboy", "a lumberjack", "a heavyweight boxer", "a biker",
                   "a football player", "a he-man"),
                  ("brawny", "beefy", "muscular", "butch", "virile", "male", "gruff"),
                  ("like a guy", "with a wide-chested, masculine bearing", "broad and manly"),
                  ("you were the strongest man in town", "you had big muscles")),
    "feminine": (("a ballerina", "a princess", "a lady in heels", "a woman in a long dress", "a graceful girl"),
                 ("girlish", "womanly", "elegant", "delicate", "graceful", "effeminate", "lady-like"),
                 ("gracefully", "delicately", "prettily", "with soft, feminine steps"),
                 ("you were wearing high heels", "you were a lady at a ball")),
    "youthful": (("a student", "a young guy", "a young girl", "someone in their prime", "a university student",
                  "a fit young adult"),
                 ("young", "youthful", "sprightly", "fresh-faced", "boyish", "youthful-looking"),
                 ("nimbly", "lightly, like a young person", "with young legs"),
                 ("you were young and healthy", "you had youth on your side")),
    "active": (("a fitness instructor", "a personal trainer", "a sports coach", "an aerobics teacher",
                "someone on a morning jog"),
               ("sporty", "zestful", "animated", "vibrant", "high-energy", "energized"),
               ("animatedly", "vibrantly", "with lots of vitality"),
               ("you just had three coffees", "you could not wait to get there")),
    "proud": (("an emperor", "a general inspecting the troops", "a lord", "a winner on the podium", "a rooster"),
              ("arrogant", "pompous", "smug", "conceited", "vain", "self-important", "stately"),
              ("arrogantly", "pompously", "smugly", "with the nose up, smugly"),
              ("you owned the place", "everyone was admiring you")),
    "sad": (("a mourner", "someone at a funeral", "a lonely person", "someone who lost a friend"),
            ("unhappy", "blue", "despondent", "forlorn", "woeful", "crestfallen"),
            ("forlornly", "despondently", "unhappily", "with drooping shoulders, sadly"),
            ("you were about to cry", "you had lost your job")),
    "angry": (("an angry boss", "a raging bull", "a hothead", "a furious customer"),
              ("cross", "wrathful", "seething", "annoyed", "heated", "hot-tempered", "bad-tempered"),
              ("crossly", "wrathfully", "heatedly", "resentfully"),
              ("someone insulted you", "you were ready to explode")),
    "happy": (("someone on vacation", "a person in love", "someone who got a promotion"),
              ("elated", "ecstatic", "overjoyed", "carefree", "sunny", "chipper", "thrilled"),
              ("blissfully", "contentedly", "with a smile on the face"),
              ("you were in love", "everything was going right", "it was your birthday")),
    "childish": (("a kindergartner", "a small child", "a schoolboy", "a little girl", "a kid at recess"),
                 ("silly", "goofy", "infantile", "bratty"),
                 ("sillily", "goofily", "in a silly, childish way"),
                 ("you were six years old", "you were playing tag")),
    "not-confident": (("a wallflower", "a new employee on the first day", "a scared mouse", "an intruder"),
                      ("hesitant", "anxious", "jittery", "uneasy", "fearful", "apologetic", "tentative"),
                      ("uneasily", "fearfully", "apologetically", "warily", "tentatively"),
                      ("you did not belong here", "everyone was judging you")),
    "giant": (("a titan", "a golem", "a huge bear", "a sumo wrestler", "a big heavy robot"),
              ("gigantic", "giant", "heavy", "huge", "ogre-like"),
              ("heavily", "clumsily and heavily", "with huge thudding steps"),
              ("you weighed a ton", "you were twenty feet tall")),
    "musical": (("a broadway star", "a tap dancer", "a showman", "a musical theatre performer"),
                ("theatrical", "jazzy", "flamboyant", "dramatic", "showbiz"),
                ("theatrically", "jazzily", "with jazz hands", "dramatically, as if performing"),
                ("you were on stage", "music was playing for you")),
    "chimpira": (("a gang member", "a hooligan", "a mobster", "a yakuza", "a street tough"),
                 ("menacing", "cocky", "intimidating", "street-tough", "insolent"),
                 ("menacingly", "cockily", "insolently"),
                 ("you were picking a fight", "you ruled the street")),
    "normal": (("an ordinary person", "anybody on the street", "a typical pedestrian"),
               ("normal", "ordinary", "regular", "standard", "neutral", "default"),
               ("regularly", "in a normal manner", "without character", "casually, with no particular style"),
               ("nothing special was going on",)),
}
_STYLE_VERBS = ("walk", "move", "stroll", "go", "walk along", "step", "carry yourself")
_GAITS = ("walk", "gait", "stride", "movement", "steps")
_WHO = ("{verb} like {}", "{verb} the way {} would")
_HOW = ("{verb} {}",)
_AS_IF = ("{verb} as if {}",)
_ADJ = ("{verb} in a {} way", "a {} {gait}", "make the {gait} {}", "make it more {}", "give the {gait} a {} feel",
        "more {}", "{} please", "look {}", "act {}", "i want a {} {gait}")


@functools.cache
def reader_wordings() -> dict[str, tuple[str, str]]:
    """Each string of the grammar -> its edit as the reader names it (kind, what it asks for);
    a string two edits write stays the first's."""
    out: dict[str, tuple[str, str]] = {}
    for (kind, direction), (verbs, nouns, wrongs) in _WORDS.items():
        edit = ("adjustment", asked_edit(("fine", kind, default_amount(kind, direction), "")))
        texts = [frame.format(form.format(**_FILL[side]))
                 for side in _SIDES.get(kind, ("",))
                 for forms, frames in ((verbs, _ASK), (nouns, _WANT), (wrongs, _WRONG))
                 for form, frame in itertools.product(forms, frames)]
        out.update((t, edit) for t in _unique(texts) if t not in out)
    for style, (who, adjectives, adverbs, clauses) in _STYLES.items():
        edit = ("style", asked_edit(("style", "normal", style, "walk")))
        texts = [frame.format(form, verb=verb, gait=gait)
                 for forms, frames in ((who, _WHO), (adverbs, _HOW), (clauses, _AS_IF), (adjectives, _ADJ))
                 for form, frame, verb, gait in itertools.product(forms, frames, _STYLE_VERBS, _GAITS)]
        out.update((t, edit) for t in _unique(texts) if t not in out)
    return out
