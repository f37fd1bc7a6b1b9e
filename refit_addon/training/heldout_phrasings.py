"""Phrasings that never enter training: how animators might say what the templates say.

``instructions.py`` writes the training instructions; these are a separate list, written
apart from them, for measuring what the text encoder and the model make of wording they
never saw (``scripts/calibrate_understanding.py``, the model card). A test checks that no
string here is a training instruction. ``DEV_*`` is a third list, for choosing how the
instruction reader is trained (``scripts/train_reader.py``), so the held-out lists stay a
test. ``UNKNOWN`` holds text no edit should claim to know: requests outside motion editing,
keyboard noise, and instructions in other languages (the encoder, all-MiniLM-L6-v2, is
trained on English).
"""

from __future__ import annotations

import functools

#: style -> phrasings of "walk in this style" (the content the held-out walks have).
STYLE = {
    "old": ("shuffle along like a grandpa", "walk as if you were ninety years old", "move like a senior citizen",
            "walk with stiff, creaky old joints", "walk like somebody's grandmother"),
    "tired": ("walk like you just finished a marathon", "drag yourself along, worn out",
              "walk as though you have no energy left", "trudge along exhausted"),
    "masculine": ("walk like a macho guy", "give the walk a manlier swagger", "walk like a tough, burly man",
                  "walk with a broad-shouldered male gait"),
    "feminine": ("walk like a lady", "give the walk a graceful, womanly feel", "walk with a dainty, girly step",
                 "walk like a fashion model on a catwalk"),
    "youthful": ("walk like a teenager", "put a spring in the step like a young kid", "walk with a young person's bounce",
                 "walk like you are twenty again"),
    "active": ("walk with a lot of pep", "walk briskly and full of energy", "make the walk bouncy and upbeat",
               "power-walk"),
    "proud": ("strut like a peacock", "walk tall and pleased with yourself", "walk like a king"),
    "sad": ("walk like you just got bad news", "mope along", "walk with a heavy heart"),
    "angry": ("storm off in a rage", "stomp along mad", "walk like you want to fight someone"),
    "happy": ("walk with a skip of joy", "walk like you just won the lottery", "stroll along in a great mood"),
    "not-confident": ("walk nervously, unsure of yourself", "walk like you are afraid to be noticed",
                      "creep along self-consciously"),
    "neutral": ("walk plainly with no attitude", "walk in a normal everyday way", "take the style out of the walk"),
}

#: (adjustment kind, direction) -> phrasings.
ADJUSTMENT = {
    ("arm_raise", 1): ("get that right hand up higher", "put the right arm up more", "reach higher with the right arm",
                       "right hand way up"),
    ("arm_raise", -1): ("bring the left arm down lower", "let the left hand hang lower", "left arm lower please"),
    ("speed", 1): ("snappier", "pick up the pace", "hurry it up", "make the timing quicker"),
    ("speed", -1): ("take it slower", "slow the whole thing down", "ease off the tempo", "make it more leisurely"),
    ("crouch", -1): ("sink lower into the knees", "get down lower to the ground", "more bend in the knees"),
    ("crouch", 1): ("stand up straighter", "less knee bend", "get taller"),
    ("lean", 1): ("hunch over more", "lean into it more", "tip the chest forward"),
    ("lean", -1): ("rock the torso back a little", "arch back more", "pull the shoulders back and lean away"),
    ("head_turn", 1): ("glance to the left", "look over to the left side", "eyes to the left"),
    ("head_turn", -1): ("glance to the right", "look over to the right side", "eyes to the right"),
    ("head_pitch", 1): ("look up at the sky", "chin up", "gaze upwards"),
    ("head_pitch", -1): ("look at the floor", "head down", "stare at your feet"),
    ("stance", 1): ("plant the feet wider", "stand with the legs further apart", "spread the legs more"),
    ("stance", -1): ("feet together", "stand with the legs closer", "tighter stance"),
    ("arm_swing", 1): ("swing the arms more freely", "bigger arm swings", "let the arms swing a lot"),
    ("arm_swing", -1): ("less arm swing", "keep the arms tight to the body", "stop swinging the arms so much"),
    ("kick_height", 1): ("kick way higher", "get the kick up to head height", "a higher kick please"),
}

#: (donor action, side) -> phrasings.
PART = {
    ("wave", "right"): ("give a wave with the right hand", "wave hi with the right hand", "say hello with a right-hand wave"),
    ("wave", "left"): ("give a wave with the left hand", "left hand waving hello"),
    ("raise", "left"): ("stick the left hand up", "left hand up in the air", "hold up the left arm"),
    ("raise", "right"): ("stick the right hand up", "reach up with the right arm"),
    ("punch", "right"): ("jab with the right fist", "throw a right hook", "hit forward with the right fist"),
    ("punch", "left"): ("jab with the left fist", "throw a left hook"),
    ("kick", "left"): ("boot forward with the left leg", "do a front kick with the left foot"),
    ("kick", "right"): ("front kick with the right foot", "kick out with the right foot"),
    ("bow", ""): ("take a deep bow", "bow down politely", "bow like a butler"),
    ("walk", ""): ("stroll forward", "take a few steps ahead", "walk on ahead"),
    ("call", "right"): ("wave someone over with the right hand", "gesture come here with the right hand"),
}

#: Text an edit should not claim to understand.
UNKNOWN = {
    "nonsense": ("asdfgh", "qwerty uiop", "xyz xyz xyz", "lorem ipsum dolor sit amet", "the quick brown fox",
                 "42", "hmm", "aaaaaaa", "blue seven window", "zxcv bnm"),
    "not motion editing": ("DELETE ALL KEYFRAMES", "render the scene in 4k", "make me a sandwich",
                           "open the file menu", "bake the lighting", "set the frame rate to 24",
                           "what time is it", "change the material to red", "add a camera",
                           "export to fbx", "play the guitar", "solve this equation"),
    "other languages": ("右手をもっと高く上げて", "老人のように歩いて", "像老人一样走路", "把右手举高一点",
                        "lève la main droite plus haut", "marche comme un vieil homme",
                        "hebe die rechte Hand höher", "geh wie ein alter Mann",
                        "levanta la mano derecha más alto", "camina como un anciano",
                        "alza la mano destra", "anda como um velho", "오른손을 더 높이 들어",
                        "подними правую руку выше"),
}


def expected_kind(group: str) -> str:
    """The kind a reading should report for a held-out group."""
    return {"style": "style", "adjustment": "adjustment", "part": "body part"}[group]


def heldout() -> dict[str, list[str]]:
    """Group ("style", "adjustment", "part") -> every held-out phrasing of it."""
    return {"style": [p for ps in STYLE.values() for p in ps],
            "adjustment": [p for ps in ADJUSTMENT.values() for p in ps],
            "part": [p for ps in PART.values() for p in ps]}


#: Development phrasings, written apart from both lists above: what the instruction reader's
#: training recipe is chosen on (``scripts/train_reader.py``), so the held-out phrasings above
#: stay a test. Never in training either (a test checks).
DEV_STYLE = {
    "old": ("hobble along like an old-timer", "walk the way my grandfather does"),
    "tired": ("walk as if you pulled an all-nighter", "plod along, totally beat"),
    "masculine": ("walk like a big tough guy", "walk with a rugged, manly stride"),
    "feminine": ("walk with an elegant, ladylike sway", "walk like a graceful woman"),
    "youthful": ("walk like a kid in high school", "walk with the energy of a young adult"),
    "active": ("walk with a lot of zip", "march along full of vigour"),
    "proud": ("walk with your nose in the air", "parade around like a champion"),
    "sad": ("shuffle along feeling down", "walk like someone who is grieving"),
    "angry": ("walk in a furious huff", "march off fuming"),
    "happy": ("bounce along cheerfully", "walk like it is the best day ever"),
    "not-confident": ("walk timidly, trying not to be seen", "walk like a nervous new kid"),
    "neutral": ("just walk normally, nothing special", "a plain ordinary walk"),
}
DEV_ADJUSTMENT = {
    ("arm_raise", 1): ("lift the right arm up more", "right arm higher up", "the right hand should go up further"),
    ("arm_raise", -1): ("let the left arm drop down", "the left hand should sit lower"),
    ("speed", 1): ("speed the whole thing up", "quicker please", "play it faster", "make it brisker"),
    ("speed", -1): ("slow it right down", "more slowly please", "go at a slower tempo", "make it less rushed"),
    ("crouch", -1): ("bend the knees deeper", "squat down more", "get the hips down low"),
    ("crouch", 1): ("straighten the legs up", "stand more upright"),
    ("lean", 1): ("fold the torso forward more", "tilt the whole body forward", "more forward tilt in the torso"),
    ("lean", -1): ("lean the upper body backwards", "tilt the chest back", "sway the torso backwards"),
    ("head_turn", 1): ("rotate the head over to the left", "look toward the left"),
    ("head_turn", -1): ("rotate the head over to the right", "look toward the right"),
    ("head_pitch", 1): ("tilt the head upward", "raise the eyes to the ceiling"),
    ("head_pitch", -1): ("tilt the head downward", "look down at the ground"),
    ("stance", 1): ("widen the feet", "a broader stance", "more space between the feet"),
    ("stance", -1): ("bring the feet closer together", "narrow the stance"),
    ("arm_swing", 1): ("more swing in the arms", "pump the arms harder"),
    ("arm_swing", -1): ("swing the arms less", "calmer arms, less swinging", "hardly swing the arms"),
}
DEV_PART = {
    ("wave", "right"): ("right hand waves hi",),
    ("raise", "left"): ("left hand raised up high",),
    ("punch", "right"): ("punch forward with the right hand",),
    ("kick", "left"): ("kick forward with the left foot",),
    ("bow", ""): ("make a polite bow",),
    ("call", "right"): ("motion someone to come over with the right hand",),
}


def _edits(style: dict, adjustment: dict, part: dict) -> dict[str, tuple[str, str]]:
    """Phrasing -> its edit as a reading names it: (kind, what it asks for, in words); "neutral"
    is the plain, normal style."""
    from .instructions import asked_edit, default_amount

    out = {t: ("style", asked_edit(("style", "normal", "normal" if name == "neutral" else name, "walk")))
           for name, ts in style.items() for t in ts}
    out.update({t: ("adjustment", asked_edit(("fine", kind, default_amount(kind, d), "")))
                for (kind, d), ts in adjustment.items() for t in ts})
    out.update({t: ("body part", asked_edit(("part", action, side)))
                for (action, side), ts in part.items() for t in ts})
    return out


@functools.cache
def asks() -> dict[str, str]:
    """Each held-out phrasing -> what it asks for, in a reading's words (``Reading.asks``)."""
    return {t: words for t, (_, words) in edits().items()}


def edits() -> dict[str, tuple[str, str]]:
    """Each held-out phrasing -> its edit as the instruction reader names it: (kind, what it asks for)."""
    return _edits(STYLE, ADJUSTMENT, PART)


def dev_edits() -> dict[str, tuple[str, str]]:
    """Each development phrasing -> its edit, (kind, what it asks for)."""
    return _edits(DEV_STYLE, DEV_ADJUSTMENT, DEV_PART)
