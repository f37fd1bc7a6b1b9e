"""Edit instructions from templates: many paraphrases for every case the generators produce.

The shared mocap has labels, not captions (data README), so instructions are written here:
per style, per donor action and side, per adjustment kind, direction and amount. Every
case expands to a fixed list of strings, so the set of all instructions is finite and the
trainer embeds each string once. All strings are lower case, and "left" and
"right" only ever name the character's sides, which makes mirroring a word swap
(``mirror_text``) that lands on another string of the same set.
"""

from __future__ import annotations

from ..core.text import mirror_text
from .adjustments import KINDS

#: Dataset style labels that mean the same thing in instructions.
_STYLE_SYNONYMS = {"elderly": "old", "exhausted": "tired", "masculinity": "masculine"}


def style_key(label: str) -> str:
    """The instruction style of a dataset style label ("elderly" and "old" are one style)."""
    return _STYLE_SYNONYMS.get(label, label)


#: style -> (ways to say "how", adjectives for "make it look ...").
STYLE_WORDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "old": (("like an old person", "like an elderly person", "the way an old man would", "like a frail old person",
             "like a grandpa", "like a grandma", "like someone with a bad back", "like a ninety-year-old",
             "stiffly, like an old man", "with stiff old joints", "shuffling like an old man",
             "hunched over like an old lady", "with the careful steps of an old person"),
            ("old", "elderly", "aged", "frail", "decrepit", "ancient", "old and frail")),
    "proud": (("proudly", "with pride", "like a proud person", "with the chest out, proudly",
               "with the chin held high", "strutting proudly", "like someone who just won a medal",
               "with a puffed-up chest", "haughtily", "with great dignity", "like a champion on parade"),
              ("proud", "self-satisfied", "dignified", "haughty", "regal", "triumphant", "lordly")),
    "angry": (("angrily", "in an angry way", "like someone who is furious", "with anger",
               "furiously", "in a rage", "with clenched fists, angrily", "stomping angrily", "irritably",
               "like someone who is fuming", "with barely contained rage", "like someone who is really mad",
               "in a huff"),
              ("angry", "furious", "aggressive", "mad", "enraged", "irritated", "livid", "hostile")),
    "sad": (("sadly", "in a sad way", "like a depressed person", "dejectedly", "with a gloomy mood",
             "sorrowfully", "miserably", "like someone who just got bad news", "with the head hanging, sadly",
             "mournfully", "like someone who is heartbroken", "glumly", "downheartedly"),
            ("sad", "depressed", "gloomy", "sorrowful", "miserable", "heartbroken", "melancholic", "downcast")),
    "tired": (("tiredly", "like an exhausted person", "as if exhausted", "wearily", "like someone worn out",
               "dragging the feet", "like someone who hasn't slept", "sluggishly", "drowsily",
               "like after a long shift", "with no energy remaining", "as if about to fall asleep",
               "like someone who just ran a marathon", "dragging the feet, completely spent"),
              ("tired", "exhausted", "weary", "worn out", "sleepy", "drained", "fatigued", "sluggish")),
    "happy": (("happily", "cheerfully", "joyfully", "like a happy person", "in a cheerful way",
               "with a spring in the step", "with a happy bounce", "like someone in a great mood", "gleefully",
               "merrily", "in high spirits", "like someone who just got good news", "joyously",
               "with a big smile, happily"),
              ("happy", "cheerful", "joyful", "upbeat", "jolly", "glad", "delighted", "bubbly")),
    "childish": (("childishly", "like a child", "playfully", "in a playful, childlike way",
                  "like a little kid", "like a toddler", "like a five-year-old", "skipping like a kid",
                  "in a kiddish way", "like a child at play", "immaturely", "like a little boy"),
                 ("childish", "playful", "childlike", "kiddish", "immature", "kid-like", "babyish")),
    "feminine": (("in a feminine way", "femininely", "with a feminine style",
                  "with feminine grace", "like a woman", "girlishly", "with swaying hips",
                  "daintily", "in a womanly way", "elegantly, like a lady"),
                 ("feminine", "ladylike", "womanly", "girly", "dainty", "graceful and feminine")),
    "masculine": (("in a masculine way", "with a masculine style", "in a manly way",
                   "like a man", "like a macho man", "in a macho way", "with a broad, masculine posture", "manfully",
                   "like a strong man", "in a rugged, manly way", "with masculine strength"),
                  ("masculine", "manly", "macho", "rugged", "manful")),
    "active": (("energetically", "actively", "with lots of energy", "vigorously", "in a lively way",
                "dynamically", "full of energy", "like an athlete", "with vigor",
                "peppily", "like someone full of beans", "spiritedly", "with lots of drive"),
               ("energetic", "active", "lively", "dynamic", "vigorous", "peppy", "spirited", "athletic")),
    "youthful": (("youthfully", "like a young person", "in a youthful way", "with youthful energy",
                  "like someone in their twenties", "like a young adult", "with youthful vigor",
                  "like a young man", "with the ease of youth", "like a college student", "like a young woman"),
                 ("youthful", "young", "young-looking", "fresh", "teenage", "spry")),
    "not-confident": (("without confidence", "timidly", "shyly", "hesitantly", "like an insecure person",
                       "nervously", "insecurely", "awkwardly, without confidence", "like someone who is unsure",
                       "self-consciously", "like someone afraid of being noticed", "meekly", "anxiously",
                       "with hesitation", "bashfully"),
                      ("unconfident", "timid", "insecure", "shy", "nervous", "meek", "self-conscious", "unsure",
                       "bashful")),
    "giant": (("like a giant", "like a huge, heavy giant", "as if you were a giant", "heavily, like a giant",
               "like a huge troll", "like an ogre", "like a lumbering giant", "with big, heavy steps like a giant",
               "with heavy, lumbering steps", "ponderously", "like a massive creature", "as if ten feet tall",
               "like a colossus", "like a big, heavy monster"),
              ("giant-like", "huge and heavy", "enormous", "hulking", "lumbering", "colossal", "massive")),
    "musical": (("like in a musical", "theatrically, like a musical performer", "in a musical style",
                 "with musical flair", "like a broadway performer", "like on stage in a musical",
                 "dramatically, like on stage", "like a song-and-dance number", "showily, like a stage performer",
                 "with showbiz flair", "as if singing on stage", "like a musical theatre actor",
                 "rhythmically, like in a musical"),
                ("theatrical", "musical", "broadway-like", "showy", "stagey", "flamboyant")),
    "chimpira": (("like a thug", "like a street punk", "in a thuggish way", "like a delinquent",
                  "with a swaggering thug attitude", "like a gangster", "like a hoodlum", "with a swagger",
                  "like a punk", "like a yakuza underling", "like a street thug looking for trouble",
                  "menacingly, like a thug", "with a cocky swagger", "like a troublemaker"),
                 ("thuggish", "delinquent", "thug-like", "gangster-like", "punkish", "cocky")),
}
NEUTRAL_HOW = ("normally", "in a neutral way", "without any particular style", "in a plain, ordinary way",
               "in a normal way", "like a regular person", "naturally", "with no style", "in a standard way",
               "plainly", "like an average person")

#: What the performer does in each content, as a verb phrase ("{verb} like an old person").
CONTENT_VERBS: dict[str, tuple[str, ...]] = {
    "walk": ("walk",), "run": ("run",), "dash": ("dash", "sprint"),
    "walk-back": ("walk backwards",), "walk-left": ("walk to the left",), "walk-right": ("walk to the right",),
    "walk-turn-left": ("walk and turn left",), "walk-turn-right": ("walk and turn right",),
    "wave-left-hand": ("wave the left hand",), "wave-right-hand": ("wave the right hand",),
    "wave-both-hands": ("wave both hands",), "raise-up-left-hand": ("raise the left hand",),
    "raise-up-right-hand": ("raise the right hand",), "raise-up-both-hands": ("raise both hands",),
    "bow": ("bow",), "bye": ("wave goodbye",), "byebye": ("wave bye-bye",), "guide": ("show the way",),
    "respond": ("respond",), "call": ("call out",), "punch": ("punch",), "kick": ("kick",),
    "slash": ("slash",), "dance-long": ("dance",), "dance-short": ("dance",),
}
_GENERIC_VERBS = ("move", "do it")

_STYLE_TEMPLATES = ("{verb} {how}", "{verb} {how} instead", "now {verb} {how}", "do the same motion {how}",
                    "perform it {how}", "same motion, but {how}", "redo this {how}",
                    "make them {verb} {how}", "the character should {verb} {how}", "the character moves {how}",
                    "same thing, {how}", "play it {how}", "act it out {how}", "more {how}", "try it {how}")
_ADJ_TEMPLATES = ("make it look {adj}", "make the motion {adj}", "make the movement look {adj}",
                  "the motion should look {adj}",
                  "make it {adj}", "make them look {adj}", "give it an overall {adj} feel", "make it more {adj}",
                  "the character should look {adj}", "give the motion a more {adj} feel", "go for a more {adj} look")
_NEUTRAL_TEMPLATES = ("{verb} {how}", "just {verb} {how}", "do it {how}", "perform it {how}",
                      "remove the style", "make it look normal", "go back to a neutral style",
                      "make them {verb} {how}", "the character should {verb} {how}", "{verb} {how} again",
                      "take the style out", "make it neutral", "strip out the styling", "no style, just the plain motion",
                      "back to a normal motion", "the character moves {how}")
_FROM_TEMPLATES = ("{verb} {how} instead of {how_from}", "stop looking {adj_from}",
                   "{verb} {how}, not {adj_from}")


def _verbs(content: str) -> tuple[str, ...]:
    return CONTENT_VERBS.get(content, ()) + _GENERIC_VERBS


def style_instructions(source_style: str, target_style: str, content: str) -> list[str]:
    """Ways to ask for ``target_style`` on a motion performed in ``source_style`` (dataset labels)."""
    src, tgt = style_key(source_style), style_key(target_style)
    verbs = _verbs(content)
    out = []
    if tgt == "normal":
        out += [t.format(verb=v, how=h) for t in _NEUTRAL_TEMPLATES for v in verbs for h in NEUTRAL_HOW]
    else:
        how, adj = STYLE_WORDS[tgt]
        out += [t.format(verb=v, how=h) for t in _STYLE_TEMPLATES for v in verbs for h in how]
        out += [t.format(adj=a) for t in _ADJ_TEMPLATES for a in adj]
    if src != "normal":
        how_from, adj_from = STYLE_WORDS[src]
        how = NEUTRAL_HOW if tgt == "normal" else STYLE_WORDS[tgt][0]
        out += [t.format(verb=v, how=h, how_from=hf, adj_from=af) for t in _FROM_TEMPLATES
                for v in verbs[:1] for h in how[:2] for hf in how_from[:2] for af in adj_from[:1]]
    return _unique(out)


# ---------------------------------------------------------------------------------------------
# Body-part replacement: what the donor's part does

_HAND = {"left": "the left hand", "right": "the right hand", "both": "both hands"}
_ARM = {"left": "the left arm", "right": "the right arm", "both": "both arms"}
_LEG = {"left": "the left leg", "right": "the right leg"}

#: donor action -> templates ({hand}, {arm}, {leg} filled from the side).
_PART_TEMPLATES: dict[str, tuple[str, ...]] = {
    "wave": ("wave {hand}", "wave with {hand}", "wave {arm}", "raise {hand} and wave", "wave hello with {hand}",
             "wave {hand} in greeting", "greet someone by waving {hand}",
             "do a friendly wave with {hand}"),
    "raise": ("raise {hand}", "lift {arm} up", "put {hand} up", "raise {arm} above the head",
              "put {hand} up in the air", "{hand} up", "put {hand} up high", "reach {arm} up toward the sky"),
    "bye": ("wave goodbye with {hand}", "say goodbye with {hand}", "wave {hand} to say goodbye",
            "wave farewell with {hand}", "give a goodbye wave with {hand}", "see someone off with a wave of {hand}"),
    "byebye": ("wave bye-bye with {hand}", "wave {hand} to say bye-bye", "say bye-bye with {hand}",
               "do a bye-bye wave with {hand}", "wave {hand} bye-bye", "give a little bye-bye with {hand}"),
    "call": ("call someone over with {hand}", "beckon with {hand}", "call out with {hand} raised",
             "motion someone to come closer with {hand}",
             "signal someone to come with {hand}"),
    "guide": ("show the way with {hand}", "point the way with {arm}", "guide someone with {hand}",
              "gesture the direction with {hand}", "direct someone with {hand}", "indicate the way with {arm}",
              "usher someone along with {hand}", "show the direction with {hand}"),
    "respond": ("respond with {hand}", "answer with a gesture of {hand}", "react with {hand}",
                "reply with {hand}", "give a response with {hand}", "acknowledge someone with {hand}"),
    "punch": ("punch with {arm}", "throw a punch with {hand}", "punch forward with {arm}", "strike with {hand}",
              "jab with {hand}", "throw a jab with {arm}", "punch straight ahead with {hand}", "hit forward with {arm}"),
    "slash": ("slash with {arm}", "make a slashing motion with {arm}", "swing {arm} like a sword",
              "cut through the air with {arm}", "do a sword slash with {arm}", "chop with {arm} like a blade",
              "hack with {arm} like a sword"),
    "bow": ("bow", "do a bow", "do a bow with the upper body", "take a bow", "bend forward in a bow",
            "bow down", "give a bow", "bow politely", "bend at the waist in a bow"),
    "kick": ("kick with {leg}", "kick forward with {leg}", "do a kick with {leg}", "kick",
             "kick out with {leg}", "throw a kick with {leg}", "kick {leg} forward", "do a front kick with {leg}"),
    "walk": ("walk forward", "walk", "start walking", "take steps forward", "walk with the legs",
             "walk ahead", "walk straight ahead", "take a few steps forward"),
    "run": ("run", "run forward", "jog forward", "run with the legs", "run ahead", "break into a run", "start running",
            "run straight ahead"),
    "walk-back": ("walk backwards", "step backwards", "take steps backwards",
                  "back up", "walk in reverse", "back away", "take a few steps back"),
    "walk-left": ("walk to the left", "step sideways to the left", "side-step to the left",
                  "walk sideways to the left", "move sideways to the left", "sidestep left",
                  "take a few steps to the left"),
    "walk-turn-left": ("walk and turn left", "walk in a curve to the left", "turn left while walking",
                       "turn left as you walk", "walk and veer left", "curve to the left while walking",
                       "walk, then turn to the left"),
}
# Walking to the right is walking to the left, mirrored (word for word, as ``mirror_text``).
_PART_TEMPLATES["walk-right"] = tuple(mirror_text(t) for t in _PART_TEMPLATES["walk-left"])
_PART_TEMPLATES["walk-turn-right"] = tuple(mirror_text(t) for t in _PART_TEMPLATES["walk-turn-left"])


def part_instructions(action: str, side: str) -> list[str]:
    """Ways to ask for a donor's ``action`` done with ``side`` ("left", "right", "both", "")."""
    fill = {"hand": _HAND.get(side, "the hands"), "arm": _ARM.get(side, "the arms"), "leg": _LEG.get(side, "a leg")}
    return _unique(t.format(**fill) for t in _PART_TEMPLATES[action])


# ---------------------------------------------------------------------------------------------
# Fine-grained adjustments

def _size(amount: float, options: tuple[float, ...]) -> str:
    """"small", "middle" or "large" among the options of the same direction."""
    same_side = sorted(abs(a) for a in options if a * amount > 0)
    if len(same_side) > 1 and abs(amount) == same_side[0]:
        return "small"
    if len(same_side) > 1 and abs(amount) == same_side[-1]:
        return "large"
    return "middle"


def _amount_words(amount: float, options: tuple[float, ...], unit: str) -> tuple[str, ...]:
    """Adverbs for an amount ("a bit", "", "a lot") plus the number where it has a unit."""
    size = abs(amount)
    number = {"deg": f"by {size:g} degrees", "m": f"by {size * 100:g} centimetres"}.get(unit)
    words = {"small": ("a bit", "slightly", "a little"), "middle": ("",), "large": ("a lot", "considerably")}
    value = round(size * 100) if unit == "m" else round(size)
    spelled = {"deg": f"by {_NUMBER_WORDS.get(value)} degrees",
               "m": f"by {_NUMBER_WORDS.get(value)} centimetres"}.get(unit) if value in _NUMBER_WORDS else None
    return words[_size(amount, options)] + ((number,) if number else ()) + ((spelled,) if spelled else ())


#: The numbers ``adjustments.KINDS`` asks for (degrees, centimetres) in words.
_NUMBER_WORDS = {5: "five", 10: "ten", 15: "fifteen", 20: "twenty", 30: "thirty", 40: "forty",
                 45: "forty-five", 60: "sixty"}


def _comparatives(amount: float, options: tuple[float, ...]) -> dict[str, tuple[str, ...]]:
    """Slots {more}, {higher}, ... filled with that word qualified by the amount's size."""
    qualifiers = {"small": ("a bit ", "slightly "), "middle": ("",), "large": ("much ", "a lot ")}
    qualifiers = qualifiers[_size(amount, options)]
    return {w: tuple(q + w for q in qualifiers) for w in ("more", "less", "higher", "lower", "wider", "taller")}


_ARM_RAISE = {
    1: ("raise {arm} {amt}", "lift {arm} {amt}", "raise {hand} {amt}", "hold {arm} {higher}", "keep {arm} {higher}",
        "bring {arm} up {amt}", "{arm} should be {higher}", "elevate {arm} {amt}", "lift {arm} {higher}",
        "angle {arm} upward {amt}", "don't let {arm} hang so low"),
    -1: ("lower {arm} {amt}", "drop {arm} {amt}", "lower {hand} {amt}", "hold {arm} {lower}", "keep {arm} {lower}",
         "bring {arm} down {amt}", "{arm} should be {lower}", "let {arm} hang {lower}", "drop {hand} {amt}",
         "angle {arm} downward {amt}", "don't hold {arm} up so high"),
}
_SIMPLE = {  # kind -> direction -> templates
    "crouch": {-1: ("crouch lower {amt}", "bend the knees {more}", "lower the hips {amt}", "squat down {amt}",
                    "get {lower}", "crouch down {amt}",
                    "drop the hips {amt}", "sink the hips {lower}", "bend the legs {more}", "the hips should be {lower}",
                    "lower the pelvis {amt}", "more knee bend", "sink the weight down into the legs"),
               1: ("stand taller {amt}", "bend the knees {less}", "raise the hips {amt}",
                   "straighten the legs {amt}", "stand up {taller}",
                   "lift the hips {amt}", "the hips should be {higher}", "raise the pelvis {amt}",
                   "don't crouch so much", "extend the legs {amt}")},
    "lean": {1: ("lean forward {amt}", "bend the upper body forward {amt}", "lean the torso forward {amt}",
                 "hunch forward {amt}", "tilt the upper body forward {amt}",
                 "lean in {amt}", "tip the torso forward {amt}", "bend forward at the waist {amt}",
                 "the upper body should lean forward {more}", "lean the chest forward {amt}", "more forward lean"),
             -1: ("lean back {amt}", "lean backwards {amt}", "tilt the torso back {amt}",
                  "bend the upper body backwards {amt}",
                  "lean the chest back {amt}", "tip the torso back {amt}", "arch the upper body back {amt}",
                  "the torso should lean back {more}", "recline the torso {amt}", "less forward lean")},
    "head_turn": {1: ("turn the head to the left {amt}", "look to the left {amt}", "turn the head left {amt}",
                      "face the head to the left {amt}",
                      "look over to the left {amt}", "peek over the left shoulder",
                      "rotate the head to the left {amt}", "swivel the head left {amt}",
                      "point the face to the left {amt}"),
                  -1: ("turn the head to the right {amt}", "look to the right {amt}", "turn the head right {amt}",
                       "face the head to the right {amt}",
                       "look over to the right {amt}", "peek over the right shoulder",
                       "rotate the head to the right {amt}", "swivel the head right {amt}",
                       "point the face to the right {amt}")},
    "head_pitch": {1: ("look up {amt}", "tilt the head up {amt}", "raise the chin {amt}", "lift the head {amt}",
                       "lift the chin {amt}", "look upward {amt}", "tip the head back {amt}",
                       "raise the gaze {amt}", "the head should tilt up {more}"),
                   -1: ("look down {amt}", "tilt the head down {amt}", "lower the head {amt}",
                        "drop the chin {amt}",
                        "chin down", "tuck the chin {amt}", "look downward {amt}", "lower the gaze {amt}",
                        "drop the head {amt}", "the head should tilt down {more}")},
    "stance": {1: ("widen the stance {amt}", "spread the feet {wider}", "keep the feet {wider} apart",
                   "use a wider stance", "place the feet further apart {amt}",
                   "plant the feet {wider} apart", "open up the stance {amt}", "stand with the feet {wider} apart",
                   "take a broader stance", "the feet should be {wider} apart", "spread the legs {wider}"),
               -1: ("narrow the stance {amt}", "keep the feet closer together {amt}", "bring the feet closer {amt}",
                    "use a narrower stance",
                    "tighten the stance", "stand with the feet closer together {amt}",
                    "the feet should be closer together", "close up the stance {amt}", "pull the feet in {amt}")},
    "kick_height": {1: ("kick {higher}", "raise the kick {amt}", "lift {leg} {higher} in the kick",
                        "make the kick higher {amt}",
                        "kick up {higher}", "lift the kick {amt}", "aim the kick {higher}",
                        "get {leg} {higher} on the kick", "throw a higher kick", "the kick should go {higher}")},
}
_SWING = {1: ("swing {arms} {more}", "make the arm swing bigger", "use a bigger arm swing",
              "{arms} should swing {more}", "pump {arms} {more}", "more arm swing",
              "exaggerate the arm swing", "let {arms} swing more freely"),
          -1: ("swing {arms} {less}", "make the arm swing smaller", "reduce the arm swing", "keep {arms} stiller",
               "{arms} should swing {less}", "tone down the arm swing",
               "dampen the arm swing", "hold {arms} stiffer while moving")}
_SWING_ARMS = {"left": "the left arm", "right": "the right arm", "both": "the arms"}
_SPEED = {1.25: ("do it a bit faster", "speed up a little", "move slightly faster",
                 "a little quicker", "speed it up slightly", "a touch faster",
                 "slightly quicker tempo"),
          1.5: ("do it faster", "speed it up", "move faster", "go quicker",
                "faster", "increase the speed", "make it faster", "faster tempo"),
          2.0: ("do it twice as fast", "much faster", "double the speed", "move a lot faster",
                "twice the speed", "at double speed", "way faster", "speed it up a lot", "2x speed"),
          0.75: ("do it a bit slower", "slow down a little", "move slightly slower",
                 "a little slower", "ease off the pace a bit", "slow it down slightly", "a touch slower",
                 "slightly slower tempo"),
          0.5: ("do it slower", "slow it down", "half the speed", "move in slow motion",
                "slower", "at half speed", "half as fast", "reduce the speed", "make it slower", "slower tempo")}


def adjustment_instructions(kind: str, amount: float, side: str, options: tuple[float, ...], unit: str) -> list[str]:
    """Ways to ask for one fine-grained adjustment (see ``adjustments.KINDS``).

    A phrasing that names no amount ("make the arm swing smaller") asks for the direction's
    default one only (``_is_default``): served to 0.5 and 0.25 alike, its text could not say
    which a triplet wanted, and the network learned their blend, short of either. Likewise
    an arm swing phrasing that names no arm asks for both."""
    if kind == "speed":
        return list(_SPEED[amount])
    if kind == "arm_swing":  # amounts are factors: more swing above 1
        amount, options = amount - 1, tuple(a - 1 for a in options)
        templates = _SWING[1 if amount > 0 else -1]
        if side != "both":
            templates = tuple(t for t in templates if "{arms}" in t)
        slots = dict(arms=(_SWING_ARMS[side],))
    elif kind == "arm_raise":
        templates = _ARM_RAISE[1 if amount > 0 else -1]
        slots = dict(amt=_amount_words(amount, options, unit), arm=(_ARM[side],), hand=(_HAND[side],))
    else:
        templates = _SIMPLE[kind][1 if amount > 0 else -1]
        slots = dict(amt=_amount_words(amount, options, unit), leg=(_LEG.get(side, "the leg"),))
    return _expand(_sized(templates, _is_default(amount, options)), **slots, **_comparatives(amount, options))


_AMOUNT_SLOTS = ("{amt}", "{more}", "{less}", "{higher}", "{lower}", "{wider}", "{taller}")


def _sized(templates: tuple[str, ...], default: bool) -> tuple[str, ...]:
    """The templates that can say this amount: all for the default amount, else those with a slot for it."""
    return templates if default else tuple(t for t in templates if any(s in t for s in _AMOUNT_SLOTS))


def _is_default(amount: float, options: tuple[float, ...]) -> bool:
    """Whether ``amount`` is what an instruction that names no amount asks for: the middle of
    its direction's options, or the smaller of two."""
    sizes = {_size(a, options) for a in options if a * amount > 0}
    return _size(amount, options) == ("middle" if "middle" in sizes else "small")


def direction_of(kind: str, amount: float) -> int:
    """+1 or -1: which way an adjustment of ``amount`` goes (a factor above 1 is more)."""
    return 1 if amount - (1.0 if KINDS[kind].relative else 0.0) > 0 else -1


def is_default_amount(kind: str, amount: float) -> bool:
    """Whether ``amount`` is what a wording of ``kind`` that names no amount asks for."""
    return amount == default_amount(kind, direction_of(kind, amount))


def default_amount(kind: str, direction: int) -> float:
    """The amount an adjustment of ``kind`` in ``direction`` (+1 or -1) asks for when its
    instruction names none: what ``adjustment_instructions`` serves its amount-free wordings."""
    if kind == "speed":   # "do it faster", "slow it down" (_SPEED)
        return {1: 1.5, -1: 0.5}[direction]
    spec = KINDS[kind]
    shift = 1.0 if spec.relative else 0.0
    options = tuple(a - shift for a in spec.amounts)
    return next(a + shift for a in options if a * direction > 0 and _is_default(a, options))


def _expand(templates, **slots) -> list[str]:
    out = []
    for t in templates:
        combos = [{}]
        for name, values in slots.items():
            if "{" + name + "}" in t:
                combos = [{**c, name: v} for c in combos for v in values]
        out += [t.format(**c) for c in combos]
    return _unique(out)


KEEP_INSTRUCTIONS = ("keep the motion the same", "no change", "leave it as it is", "keep everything unchanged",
                     "don't change anything", "keep it exactly like this", "same motion, no edits",
                     "leave it alone", "no edits, please", "keep it as is", "don't touch the motion",
                     "it's fine as it is", "keep the animation unchanged", "don't modify anything")


# ---------------------------------------------------------------------------------------------

def _unique(strings) -> list[str]:
    """Whitespace-normalized, de-duplicated, order kept."""
    seen = {}
    for s in strings:
        s = " ".join(s.replace(" ,", ",").split())
        seen.setdefault(s, None)
    return list(seen)


def instructions_for(case: tuple) -> list[str]:
    """The paraphrases of one case: ("style", source style, target style, content),
    ("part", action, side), ("fine", adjustment kind, amount, side) or ("keep",)."""
    task, *args = case
    if task == "style":
        return style_instructions(*args)
    if task == "part":
        return part_instructions(*args)
    if task == "fine":
        kind, amount, side = args
        return adjustment_instructions(kind, amount, side, KINDS[kind].amounts, KINDS[kind].unit)
    if task == "keep":
        return list(KEEP_INSTRUCTIONS)
    raise ValueError(f"unknown instruction case {case!r}")


#: What each kind of case asks for, in the words a reading shows the user (``asked_edit``).
_STYLE_NAMES = {"not-confident": "unconfident", "chimpira": "thuggish (chimpira)", "normal": "plain (normal)"}
_FINE_WORDS = {("arm_raise", 1): "the arm higher", ("arm_raise", -1): "the arm lower",
               ("crouch", 1): "standing taller", ("crouch", -1): "a lower crouch",
               ("lean", 1): "leaning forward more", ("lean", -1): "leaning back more",
               ("head_turn", 1): "the head turned left", ("head_turn", -1): "the head turned right",
               ("head_pitch", 1): "looking up more", ("head_pitch", -1): "looking down more",
               ("stance", 1): "a wider stance", ("stance", -1): "a narrower stance",
               ("arm_swing", 1): "more arm swing", ("arm_swing", -1): "less arm swing",
               ("kick_height", 1): "a higher kick", ("speed", 1): "faster", ("speed", -1): "slower"}
_PART_WORDS = {"wave": "a wave", "raise": "a raised hand", "bye": "waving goodbye", "byebye": "waving bye-bye",
               "call": "beckoning someone over", "guide": "showing the way", "respond": "a reply gesture",
               "punch": "a punch", "slash": "a slash", "bow": "a bow", "kick": "a kick", "walk": "walking",
               "run": "running", "walk-back": "walking backwards", "walk-left": "walking to the left",
               "walk-right": "walking to the right", "walk-turn-left": "a walk turning left",
               "walk-turn-right": "a walk turning right"}


def style_name(label: str) -> str:
    """How a reading names a style: "old", "unconfident", "thuggish (chimpira)"."""
    key = style_key(label)
    return _STYLE_NAMES.get(key, key)


def asked_edit(case: tuple) -> str:
    """What an instruction of ``case`` (as ``instructions_for``) asks for, in words: "the old
    style", "less arm swing", "a wave", "no change". The side is left out (a reading names the
    parts it moves), except where it is the direction: a head turned left."""
    task, *args = case
    if task == "style":
        return f"the {style_name(args[1])} style"
    if task == "fine":
        return _FINE_WORDS[(args[0], direction_of(args[0], args[1]))]
    if task == "part":
        return _PART_WORDS[args[0]]
    if task == "keep":
        return "no change"
    raise ValueError(f"unknown instruction case {case!r}")


def fine_cases() -> list[tuple]:
    """Every ("fine", kind, amount, side) case."""
    return [("fine", kind, amount, side) for kind, spec in KINDS.items() for amount in spec.amounts
            for side in spec.sides]


class InstructionBank:
    """All instruction strings in a fixed order (the cache's list) and the lookups the sampler needs."""

    def __init__(self, strings: list[str]):
        self.strings = list(strings)
        self.index = {s: i for i, s in enumerate(self.strings)}
        missing = [mirror_text(s) for s in self.strings if mirror_text(s) not in self.index]
        if missing:
            raise ValueError(f"instruction list is not closed under mirroring, e.g. {missing[0]!r}")
        self.mirror = [self.index[mirror_text(s)] for s in self.strings]
        self._cases: dict[tuple, list[int]] = {}

    def indices(self, case: tuple) -> list[int]:
        """Indices of the case's paraphrases (``instructions_for``), memoized."""
        if case not in self._cases:
            strings = instructions_for(case)
            unknown = [s for s in strings if s not in self.index]
            if unknown:
                raise KeyError(f"instruction {unknown[0]!r} is not in the cache: rebuild it with "
                               "scripts/prepare_data.py")
            self._cases[case] = [self.index[s] for s in strings]
        return self._cases[case]


def closed_under_mirroring(strings) -> list[str]:
    """Sorted list of ``strings`` and their mirror images."""
    strings = set(strings)
    return sorted(strings | {mirror_text(s) for s in strings})
