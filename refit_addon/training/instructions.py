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
    "old": (("like an old person", "like an elderly person", "the way an old man would", "like a frail old person"),
            ("old", "elderly", "aged")),
    "proud": (("proudly", "with pride", "like a proud person", "with the chest out, proudly"),
              ("proud", "self-satisfied", "dignified")),
    "angry": (("angrily", "in an angry way", "like someone who is furious", "with anger"),
              ("angry", "furious", "aggressive")),
    "sad": (("sadly", "in a sad way", "like a depressed person", "dejectedly", "with a gloomy mood"),
            ("sad", "depressed", "gloomy")),
    "tired": (("tiredly", "like an exhausted person", "as if exhausted", "wearily", "like someone worn out"),
              ("tired", "exhausted", "weary")),
    "happy": (("happily", "cheerfully", "joyfully", "like a happy person", "in a cheerful way"),
              ("happy", "cheerful", "joyful")),
    "childish": (("childishly", "like a child", "playfully", "in a playful, childlike way"),
                 ("childish", "playful", "childlike")),
    "feminine": (("in a feminine way", "femininely", "with a feminine style"),
                 ("feminine", "ladylike")),
    "masculine": (("in a masculine way", "with a masculine style", "in a manly way"),
                  ("masculine", "manly")),
    "active": (("energetically", "actively", "with lots of energy", "vigorously", "in a lively way"),
               ("energetic", "active", "lively")),
    "youthful": (("youthfully", "like a young person", "in a youthful way", "with youthful energy"),
                 ("youthful", "young")),
    "not-confident": (("without confidence", "timidly", "shyly", "hesitantly", "like an insecure person"),
                      ("unconfident", "timid", "insecure", "shy")),
    "giant": (("like a giant", "like a huge, heavy giant", "as if you were a giant", "heavily, like a giant"),
              ("giant-like", "huge and heavy")),
    "musical": (("like in a musical", "theatrically, like a musical performer", "in a musical style",
                 "with musical flair"),
                ("theatrical", "musical")),
    "chimpira": (("like a thug", "like a street punk", "in a thuggish way", "like a delinquent",
                  "with a swaggering thug attitude"),
                 ("thuggish", "delinquent")),
}
NEUTRAL_HOW = ("normally", "in a neutral way", "without any particular style", "in a plain, ordinary way")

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
                    "perform it {how}", "same motion, but {how}", "redo this {how}")
_ADJ_TEMPLATES = ("make it look {adj}", "make the motion {adj}", "make the movement look {adj}",
                  "the motion should look {adj}")
_NEUTRAL_TEMPLATES = ("{verb} {how}", "just {verb} {how}", "do it {how}", "perform it {how}",
                      "remove the style", "make it look normal", "go back to a neutral style")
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
    "wave": ("wave {hand}", "wave with {hand}", "wave {arm}", "raise {hand} and wave", "wave hello with {hand}"),
    "raise": ("raise {hand}", "lift {arm} up", "put {hand} up", "raise {arm} above the head",
              "put {hand} up in the air"),
    "bye": ("wave goodbye with {hand}", "say goodbye with {hand}", "wave {hand} to say goodbye"),
    "byebye": ("wave bye-bye with {hand}", "wave {hand} to say bye-bye", "say bye-bye with {hand}"),
    "call": ("call someone over with {hand}", "beckon with {hand}", "call out with {hand} raised"),
    "guide": ("show the way with {hand}", "point the way with {arm}", "guide someone with {hand}",
              "gesture the direction with {hand}"),
    "respond": ("respond with {hand}", "answer with a gesture of {hand}", "react with {hand}"),
    "punch": ("punch with {arm}", "throw a punch with {hand}", "punch forward with {arm}", "strike with {hand}"),
    "slash": ("slash with {arm}", "make a slashing motion with {arm}", "swing {arm} like a sword"),
    "bow": ("bow", "do a bow", "do a bow with the upper body", "take a bow", "bend forward in a bow"),
    "kick": ("kick with {leg}", "kick forward with {leg}", "do a kick with {leg}", "kick"),
    "walk": ("walk forward", "walk", "start walking", "take steps forward", "walk with the legs"),
    "run": ("run", "run forward", "jog forward", "run with the legs"),
    "walk-back": ("walk backwards", "step backwards", "take steps backwards"),
    "walk-left": ("walk to the left", "step sideways to the left", "side-step to the left"),
    "walk-right": ("walk to the right", "step sideways to the right", "side-step to the right"),
    "walk-turn-left": ("walk and turn left", "walk in a curve to the left", "turn left while walking"),
    "walk-turn-right": ("walk and turn right", "walk in a curve to the right", "turn right while walking"),
}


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
    return words[_size(amount, options)] + ((number,) if number else ())


def _comparatives(amount: float, options: tuple[float, ...]) -> dict[str, tuple[str, ...]]:
    """Slots {more}, {higher}, ... filled with that word qualified by the amount's size."""
    qualifiers = {"small": ("a bit ", "slightly "), "middle": ("",), "large": ("much ", "a lot ")}
    qualifiers = qualifiers[_size(amount, options)]
    return {w: tuple(q + w for q in qualifiers) for w in ("more", "less", "higher", "lower", "wider", "taller")}


_ARM_RAISE = {
    1: ("raise {arm} {amt}", "lift {arm} {amt}", "raise {hand} {amt}", "hold {arm} {higher}", "keep {arm} {higher}"),
    -1: ("lower {arm} {amt}", "drop {arm} {amt}", "lower {hand} {amt}", "hold {arm} {lower}", "keep {arm} {lower}"),
}
_SIMPLE = {  # kind -> direction -> templates
    "crouch": {-1: ("crouch lower {amt}", "bend the knees {more}", "lower the hips {amt}", "squat down {amt}",
                    "get {lower}", "crouch down {amt}"),
               1: ("stand taller {amt}", "bend the knees {less}", "raise the hips {amt}",
                   "straighten the legs {amt}", "stand up {taller}")},
    "lean": {1: ("lean forward {amt}", "bend the upper body forward {amt}", "lean the torso forward {amt}",
                 "hunch forward {amt}", "tilt the upper body forward {amt}"),
             -1: ("lean back {amt}", "lean backwards {amt}", "tilt the torso back {amt}",
                  "bend the upper body backwards {amt}")},
    "head_turn": {1: ("turn the head to the left {amt}", "look to the left {amt}", "turn the head left {amt}",
                      "face the head to the left {amt}"),
                  -1: ("turn the head to the right {amt}", "look to the right {amt}", "turn the head right {amt}",
                       "face the head to the right {amt}")},
    "head_pitch": {1: ("look up {amt}", "tilt the head up {amt}", "raise the chin {amt}", "lift the head {amt}"),
                   -1: ("look down {amt}", "tilt the head down {amt}", "lower the head {amt}",
                        "drop the chin {amt}")},
    "stance": {1: ("widen the stance {amt}", "spread the feet {wider}", "keep the feet {wider} apart",
                   "use a wider stance", "place the feet further apart {amt}"),
               -1: ("narrow the stance {amt}", "keep the feet closer together {amt}", "bring the feet closer {amt}",
                    "use a narrower stance")},
    "kick_height": {1: ("kick {higher}", "raise the kick {amt}", "lift {leg} {higher} in the kick",
                        "make the kick higher {amt}")},
}
_SWING = {1: ("swing {arms} {more}", "make the arm swing bigger", "use a bigger arm swing"),
          -1: ("swing {arms} {less}", "make the arm swing smaller", "reduce the arm swing", "keep {arms} stiller")}
_SWING_ARMS = {"left": "the left arm", "right": "the right arm", "both": "the arms"}
_SPEED = {1.25: ("do it a bit faster", "speed up a little", "move slightly faster"),
          1.5: ("do it faster", "speed it up", "move faster", "go quicker"),
          2.0: ("do it twice as fast", "much faster", "double the speed", "move a lot faster"),
          0.75: ("do it a bit slower", "slow down a little", "move slightly slower"),
          0.5: ("do it slower", "slow it down", "half the speed", "move in slow motion")}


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
                     "don't change anything", "keep it exactly like this", "same motion, no edits")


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
