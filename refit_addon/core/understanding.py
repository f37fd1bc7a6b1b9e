"""How ReFit read an instruction, said before and after the edit.

An edit follows whatever vector the sentence encoder makes of the text, so a typo, a request
that is no motion edit ("DELETE ALL KEYFRAMES") or a language the encoder does not read gets
edited anyway, in silence. ``read_instructions`` tells the user instead:

- the nearest instructions ReFit was trained on (``known_instructions.safetensors``, written
  by ``scripts/export_instructions.py``: every training instruction with its kind), with the
  cosine similarity;
- the kind of edit: a vote of the nearest ``VOTERS`` known ones, each weighing
  exp((its cosine - the nearest's) / ``VOTE_WIDTH``): the nearest decides unless others are as near;
  for an adjustment, which one (the nearest of that kind's); and what it asks for, in words
  ("the old style", "less arm swing"), voted the same way among those voters. The encoder
  puts "less arm swing" 0.93 from "more arm swing", so saying which it read lets the user
  see a misreading before the edit runs (model card, "Instructions ReFit knows"). A speed is read apart
  (``SPEED_SIMILARITY``, ``SPEED_MARGIN``): its templates are few among the styles, and the
  engine re-times the source for it (core/retime.py);
- what the instruction reader (``core/reader.py``: the encoder's last layers fine-tuned to tell
  the known instructions' edits apart) reads it as asking for. The edit follows the nearest
  known instruction of that edit in the text's place (``KnownInstructions.follow``) where the
  reader reads another edit than the vote, for every style, and for an adjustment that names
  no amount in a unit unless that instruction frees a part the text holds (``PART_SLACK``);
  for an adjustment whose words name no size, one that asks for the default amount. The
  reading is that instruction's: the edit does what the reading says, and the network is conditioned on an
  instruction it was trained on, not on words it never saw (held-out styles reach their style
  more often so: model card, ``instruction_reader.safetensors``). Where the reader only turns
  the voted adjustment the other way, a nearer floor holds (``DIRECTION_SIMILARITY``); where
  no instruction of the read edit is near enough, the vote's reading stands and the edit
  follows the text. A style whose instruction the editing model's checkpoint names (the
  wording its network renders most often, ``scripts/choose_style_instructions.py``) is
  edited as that instruction, known or followed;
- for an adjustment read as a known instruction (its own or the one it follows), the amount that
  instruction asks for: a speed plays the source at it (core/retime.py);
- the parts it will move (the part predictor's reading of what the edit follows, ``parts.describe_moves``);
- for a style, its pace: how fast that style's real walks go against normal ones (the followed
  instruction's, else the voters' paces weighed as their kind votes), 1 within ``PACE_MIN`` of
  it (the engine plays the source at it);
- whether ReFit knows it: the nearest similarity at least ``KNOWN_SIMILARITY``, a threshold
  calibrated on held-out phrasings against nonsense and other languages
  (``scripts/calibrate_understanding.py``; the figures are in the model card);
- an amount past what training asked of that adjustment ("raise the right arm by 90 degrees",
  trained up to 45): the edit stops near the largest trained amount
  (``scripts/evaluate_amounts.py``), so the reading says so.

Never imports bpy.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import WEIGHTS_DIR
from .parts import describe_moves, read_instructions

KNOWN_PATH = WEIGHTS_DIR / "known_instructions.safetensors"
KINDS = ("style", "body part", "adjustment", "keep")
#: Below this cosine to the nearest known instruction, ReFit says it does not know the text
#: (model card, "Instructions ReFit knows": calibrated on held-out phrasings and unknown text).
KNOWN_SIMILARITY = 0.62
#: How many of the nearest known instructions vote on the kind, and how many are reported.
VOTERS, REPORTED = 5, 3
#: Cosine width of the kind vote: styles are most of the table ("raise the right hand daintily"
#: is 0.92 from "raise the right hand higher"), so a plain sum let near style strings outvote
#: the nearest instruction (model card, "Instructions ReFit knows").
VOTE_WIDTH = 0.02
#: An instruction reads as a speed when a known speed instruction is at least this near and
#: within this much of the nearest known one: "walk slower" is nearest to "walk" (0.75) and
#: 0.05 further from a speed; no held-out phrasing of another kind reads as one (model card,
#: "Instructions ReFit knows").
SPEED_SIMILARITY, SPEED_MARGIN = 0.55, 0.06
#: Where the reader turns the adjustment the vote read the other way ("look at the floor": voted
#: looking up, read looking down), the edit follows a known instruction of the read way this near:
#: the reader tells directions apart where the encoder does not, and the vote has found the
#: adjustment. Below it the vote stands ("set the frame rate to 24" is 0.45 from a slower speed;
#: model card, ``instruction_reader.safetensors``).
DIRECTION_SIMILARITY = 0.5
#: An adjustment read as voted follows a known wording only where the part predictor lets no
#: keypoint move more by it than by the text's own words (soft part readings: 0 or 0.3 apart on
#: the development phrasings).
PART_SLACK = 0.05
#: A style's pace nearer 1 than this share reads as none: re-timing moves every bone, so a
#: pace the style measure cannot tell from the source's is not worth it (model card, "Design
#: choices, measured": a style at its own pace).
PACE_MIN = 0.1
#: What a speed reads as asking for by the vote alone, which cannot say which way ("walk slower" is
#: 0.71 from "move faster", 0.67 from "move slightly slower"): the instruction reader gives the
#: way and the known instruction it follows the rate (``Reading.amount``); without one the source
#: plays at the network's rate. The edit's note gives the rate it played at.
SPEED_ASKS = "a change of speed"
_UNITS = ("zero one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen "
          "sixteen seventeen eighteen nineteen").split()
_TENS = {w: 10 * i for i, w in enumerate("_ _ twenty thirty forty fifty sixty seventy eighty ninety".split()) if i > 1}
_WORD = "|".join(_UNITS + list(_TENS) + ["hundred", "a", "and"])
#: An amount with its unit in an instruction: "by 90 degrees", "20 cm", "0.3 m", "by ninety degrees".
_AMOUNT = re.compile(rf"(\d+(?:\.\d+)?|(?:\b(?:{_WORD})\b[\s-]*)+)\s*"
                     r"(degrees?|deg\b|°|centimet(?:re|er)s?|cm\b|met(?:re|er)s?\b|m\b)")


#: Words that size an adjustment ("a bit higher", "much wider", "way faster"): an instruction
#: without any asks for its direction's default amount (``KnownInstructions.follow``).
_SIZE_WORDS = re.compile(r"\b(a bit|a little|a touch|a tad|tiny|slightly|somewhat|barely|hardly|lots?|loads|much|"
                         r"way|far|considerably|greatly|hugely|massively|really|very|extremely|twice|double|half|"
                         r"huge|big|small|all the way|maximum|as (?:high|low|far|wide|much) as)\b")


def _sides(text: str) -> frozenset[str]:
    """The sides a text names: "left", "right", both or none."""
    return frozenset(re.findall(r"\b(left|right)\b", text.lower()))


def _number(said: str) -> float | None:
    """"90", "ninety", "forty-five", "a hundred and twenty" -> the value; None for bare "a"."""
    if said[0].isdigit():
        return float(said)
    value, seen = 0, False
    for word in said.replace("-", " ").split():
        if word in _TENS:
            value, seen = value + _TENS[word], True
        elif word in _UNITS:
            value, seen = value + _UNITS.index(word), True
        elif word == "hundred":
            value, seen = max(value, 1) * 100, True
    return float(value) if seen else None


@dataclass(frozen=True)
class Reading:
    """What ReFit made of one instruction."""

    text: str
    kind: str                                   # one of KINDS
    parts: str                                  # "the right arm", "the whole body"
    nearest: tuple[tuple[str, float], ...]      # known instructions and their cosine, nearest first
    known: bool
    beyond_training: str | None = None          # an amount past the trained ones, said in words
    adjustment: str = ""                        # for an adjustment, which (training/adjustments.py KINDS)
    pace: float = 1.0                           # for a style, how fast its real walks go against normal ones (1: no pace)
    asks: str = ""                              # what it reads as asking for, in words ("less arm swing")
    follows: tuple[str, float] | None = None    # the known instruction the edit follows in its place, and its cosine
    amount: float | None = None                 # what the known instruction it reads as asks for (a speed: its rate)

    @property
    def similarity(self) -> float:
        return self.nearest[0][1]

    def summary(self) -> str:
        """One line for a report: "'raise ...': adjustment edit of the right arm, read as the arm
        higher, like 'raise the right hand higher' (0.93)"; "edited as '...'" where the edit follows
        a known instruction in the text's place."""
        closest, similarity = self.follows or self.nearest[0]
        asks = f", read as {self.asks}" if self.asks else ""
        asks += f" ({self.amount:g}x)" if self.adjustment == "speed" and self.amount is not None else ""
        pace = f" (its real walks go {self.pace:.2f}x as fast)" if self.pace != 1.0 else ""
        like = "edited as" if self.follows else "like"
        return f"'{self.text}': {self.kind} edit of {self.parts}{asks}{pace}, {like} '{closest}' ({similarity:.2f})"

    def warning(self) -> str | None:
        """What the panel shows under the row, the API returns and the batch prints; None if known
        (and no amount is past the trained ones)."""
        if self.known:
            return self.beyond_training
        closest, similarity = self.nearest[0]
        return (f"ReFit does not know '{self.text}'; closest: '{closest}' ({similarity:.2f}). The edit may do "
                "nothing useful: rephrase it")

    def to_dict(self) -> dict:
        return {"text": self.text, "kind": self.kind, "parts": self.parts, "known": self.known,
                "nearest": [{"text": t, "similarity": round(s, 4)} for t, s in self.nearest],
                "beyond_training": self.beyond_training, "adjustment": self.adjustment,
                "asks": self.asks, "pace": round(self.pace, 4), "amount": self.amount,
                "follows": None if self.follows is None else {"text": self.follows[0],
                                                              "similarity": round(self.follows[1], 4)}}


class KnownInstructions:
    """The table of known instructions: texts, kinds, unit vectors (N, 384), what each asks for
    in words, each style instruction's pace (``scripts/export_instructions.py``,
    ``style_paces``; 1 for the rest) and each adjustment instruction's amount (NaN for none)."""

    def __init__(self, texts: list[str], kinds: list[str], vectors: np.ndarray, adjustments: list[str] | None = None,
                 amounts: dict | None = None, paces: np.ndarray | None = None, asks: list[str] | None = None,
                 defaults: list[bool] | None = None, asked_amounts: np.ndarray | None = None):
        if not (len(texts) == len(kinds) == len(vectors)) or not set(kinds) <= set(KINDS):
            raise ValueError("a known-instruction table needs one text, kind and vector per row")
        self.texts, self.kinds, self.vectors = list(texts), list(kinds), np.asarray(vectors, np.float32)
        self.adjustments = list(adjustments) if adjustments is not None else [""] * len(texts)
        self.asks = list(asks) if asks is not None else [""] * len(texts)
        #: whether an adjustment row asks for its direction's default amount (all, if not told)
        self.defaults = [True] * len(texts) if defaults is None else [bool(d) for d in defaults]
        #: the amount each adjustment row asks for (degrees, metres or a factor); NaN where none is known
        self.asked_amounts = np.full(len(texts), np.nan) if asked_amounts is None else \
            np.asarray(asked_amounts, np.float64)
        if len(self.adjustments) != len(texts) or len(self.asks) != len(texts) or len(self.defaults) != len(texts) \
                or self.asked_amounts.shape != (len(texts),):
            raise ValueError("a known-instruction table needs one adjustment, 'asks', 'defaults' and amount entry "
                             "per row")
        self.row = {t: i for i, t in enumerate(self.texts)}
        self._rows_of: dict[tuple[str, str], list[int]] = {}   # (kind, asks) -> rows
        for i, edit in enumerate(zip(self.kinds, self.asks)):
            self._rows_of.setdefault(edit, []).append(i)
        self.amounts = dict(amounts or {})     # adjustment -> {"unit": "deg" | "m", "largest": trained}
        self.paces = np.ones(len(texts)) if paces is None else np.asarray(paces, np.float64)
        if self.paces.shape != (len(texts),) or not (self.paces > 0).all():
            raise ValueError("a known-instruction table needs one positive pace per row")

    @classmethod
    def load(cls, path: str | Path = KNOWN_PATH) -> "KnownInstructions":
        from safetensors import safe_open

        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"no known-instruction table at {path}: reinstall ReFit, or write it with "
                                    "scripts/export_instructions.py")
        with safe_open(str(path), framework="np") as f:
            meta = f.metadata()
            vectors = f.get_tensor("vectors").astype(np.float32)
            paces = f.get_tensor("paces") if "paces" in f.keys() else None
            defaults = f.get_tensor("defaults").astype(bool).tolist() if "defaults" in f.keys() else None
            asked = f.get_tensor("amounts") if "amounts" in f.keys() else None
        return cls(json.loads(meta["texts"]), json.loads(meta["kinds"]), vectors,
                   json.loads(meta.get("adjustments", "null")), json.loads(meta.get("amounts", "{}")), paces,
                   json.loads(meta.get("asks", "null")), defaults, asked)

    def beyond_training(self, text: str, nearest: int) -> str | None:
        """Words for an amount in ``text`` past the largest training asked of the adjustment
        its ``nearest`` known instruction is, in that adjustment's unit; else None."""
        trained = self.amounts.get(self.adjustments[nearest])
        found = _AMOUNT.search(text.lower())
        if trained is None or found is None:
            return None
        value, unit = _number(found.group(1).strip()), found.group(2)
        if value is None:
            return None
        in_degrees = unit.startswith(("deg", "°"))
        if in_degrees != (trained["unit"] == "deg"):
            return None
        asked = value if in_degrees else value / 100.0 if unit.startswith(("cm", "centi")) else value
        largest = trained["largest"]
        if asked <= largest * 1.05:
            return None
        shown = (lambda v: f"{v:g} degrees") if in_degrees else (lambda v: f"{v * 100:g} cm")
        return (f"'{text}' asks for {shown(asked)}; ReFit learned this edit up to {shown(largest)}, and the "
                f"result stays near that: edit again from the result for more")

    def follow(self, text: str, vector: np.ndarray, voted: tuple[str, str, str], read: tuple[str, str]) -> int | None:
        """The row an edit of ``text`` follows in its place: the nearest known instruction of the
        edit the reader reads (kind, what it asks for), naming the same sides unless a style, if
        it is as near as KNOWN_SIMILARITY, or as DIRECTION_SIMILARITY where the reader turns the
        adjustment the nearest instructions voted (kind, adjustment, what it asks for) the other
        way; else None (the edit follows the text). A style always follows one: it names no part
        or amount, and the network reaches a known style instruction more often than unseen words.
        So does an adjustment read as voted, unless it names an amount in a unit (its own words
        carry the number): the network under-edits unseen wordings ("arch back more" 3 of 6 from
        its words; model card). An adjustment with no word of size (``_SIZE_WORDS``) asks for the
        default amount, so it follows the nearest instruction that asks for that ("look up" is
        nearer "look up a lot" than "look up a bit"); one with such words, the nearest, which
        carries like words ("a tiny bit less" -> "a bit less"). A body part read as voted
        follows its own words. A voted speed follows only a speed: the speed rule
        (SPEED_SIMILARITY) reads no held-out phrasing of another kind as one, so the reader only
        gives its direction. ``understand`` drops a follow that frees a part the text holds."""
        kind, adjustment, asks = voted
        style = read[0] == "style"
        as_voted = read == (kind, asks) and not style
        if as_voted and (kind != "adjustment" or _AMOUNT.search(text.lower())):
            return None
        rows = self._rows_of.get(read, [])
        if not style:   # a style moves the whole body ("no energy left" names no side)
            sides = _sides(text)
            same = [i for i in rows if _sides(self.texts[i]) == sides]
            rows = same if same or as_voted else rows       # read as voted, the side is the text's
        if read[0] == "adjustment" and not _SIZE_WORDS.search(text.lower()):   # no size: the default
            rows = [i for i in rows if self.defaults[i]]
        if not rows:
            return None
        cosines = self.vectors[rows] @ np.asarray(vector, np.float32)
        best = int(np.argmax(cosines))
        if adjustment == "speed" and self.adjustments[rows[best]] != "speed":
            return None
        turned = kind == "adjustment" and self.adjustments[rows[best]] == adjustment and not as_voted   # the other way
        return rows[best] if cosines[best] >= (DIRECTION_SIMILARITY if turned else KNOWN_SIMILARITY) else None

    def amount_of(self, row: int) -> float | None:
        """The amount a row asks for, or None (not an adjustment, or a mirror image no case draws)."""
        amount = float(self.asked_amounts[row])
        return None if np.isnan(amount) else amount

    def reading_of(self, row: int) -> tuple[str, str, str, float]:
        """A row's kind, adjustment, what it asks for, and pace (1 within PACE_MIN of it)."""
        return self.kinds[row], self.adjustments[row], self.asks[row], _paced(float(self.paces[row]))

    def nearest_of(self, vectors: np.ndarray, adjustment: str) -> np.ndarray:
        """(N,) cosine of each vector's nearest known instruction of ``adjustment`` (-1 if none)."""
        rows = [i for i, a in enumerate(self.adjustments) if a == adjustment]
        if not rows:
            return np.full(len(vectors), -1.0, np.float32)
        return (np.asarray(vectors, np.float32) @ self.vectors[rows].T).max(axis=1)

    def nearest(self, vectors: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, k) indices and cosines of each vector's k nearest known instructions."""
        sims = np.asarray(vectors, np.float32) @ self.vectors.T
        order = np.argsort(-sims, axis=1)[:, :k]
        return order, np.take_along_axis(sims, order, axis=1)


def understand(predictor, encoder, known: KnownInstructions, reader, texts: list[str],
               styles: dict[str, str] | None = None) -> list[Reading]:
    """A Reading of each instruction (the part predictor, the text encoder, the known table, the
    instruction reader, ``core/reader.py``). ``styles``: what a style asks for -> the known
    instruction of it the editing model renders most often (its checkpoint's
    ``engine.STYLE_INSTRUCTIONS``); a text read as that style, known or followed, is edited as it
    (one that is not a known instruction of that style is passed over)."""
    texts = list(texts)
    if not texts:
        return []
    vectors = encoder.encode(texts)
    order, sims = known.nearest(vectors, max(VOTERS, REPORTED))
    speeds = known.nearest_of(vectors, "speed")
    read = reader.read(encoder.load(), texts)
    voted = [_vote(known, idx, sim, speed) for idx, sim, speed in zip(order, sims, speeds)]
    own = [known.row.get(text.lower()) for text in texts]      # a known instruction reads as its own row
    labelled = [mine if mine is not None else known.follow(text, vector, vote[:3], edit)   # the row it reads as
                for text, vector, vote, edit, mine in zip(texts, vectors, voted, read, own)]
    chosen = {asks: known.row[text] for asks, text in (styles or {}).items()   # a style: its chosen wording, one
              if text in known.row and known.asks[known.row[text]] == asks}    # the table lacks: its nearest
    labelled = [chosen.get(known.asks[row], row) if row is not None and known.kinds[row] == "style" else row
                for row in labelled]
    said = list(dict.fromkeys(texts + [known.texts[row] for row in labelled if row is not None]))
    moves_of = dict(zip(said, read_instructions(predictor, encoder, said)[0]))   # the part reading, once each
    labelled = _holding_the_parts(known, texts, voted, labelled, own, moves_of)
    follows = [row if row != mine else None for row, mine in zip(labelled, own)]   # a row in the text's place
    moves = [moves_of[known.texts[f] if f is not None else t] for t, f in zip(texts, follows)]
    readings = []
    for text, vector, idx, sim, move, vote, row, label in zip(texts, vectors, order, sims, moves, voted, follows,
                                                              labelled):
        kind, adjustment, asks, pace = vote if label is None else known.reading_of(label)
        readings.append(Reading(text, kind, describe_moves(move),
                                tuple((known.texts[i], float(s)) for i, s in zip(idx[:REPORTED], sim[:REPORTED])),
                                bool(sim[0] >= KNOWN_SIMILARITY),
                                known.beyond_training(text, int(idx[0]) if row is None else row),
                                adjustment, pace, asks,
                                None if row is None else (known.texts[row], float(known.vectors[row] @ vector)),
                                None if label is None else known.amount_of(label)))
    return readings


def _holding_the_parts(known: KnownInstructions, texts: list[str], voted, labelled, own, moves_of: dict):
    """``labelled`` without the follows of adjustments read as voted whose known instruction the
    part predictor (``moves_of``: text -> its part reading) lets move a keypoint more than the
    text (by over PART_SLACK): such a follow only changes the words, and "raise the right hand",
    nearest "raise the right hand higher", is a body-part instruction too, freeing the spine
    (model card, "Adjustments worded otherwise")."""
    def frees(text: str, row: int) -> bool:
        return float((moves_of[known.texts[row]] - moves_of[text]).max()) > PART_SLACK

    return [None if row is not None and row != mine and vote[0] == "adjustment"
            and known.reading_of(row)[:3] == tuple(vote[:3]) and frees(text, row) else row
            for text, vote, row, mine in zip(texts, voted, labelled, own)]


def _vote(known: KnownInstructions, idx: np.ndarray, sim: np.ndarray, speed: float) -> tuple[str, str, str, float]:
    """The nearest known instructions' reading (their row indices and cosines, the nearest speed
    instruction's cosine): kind, which adjustment, what it asks for, and a style's pace."""
    if speed >= SPEED_SIMILARITY and speed >= sim[0] - SPEED_MARGIN:
        return "adjustment", "speed", SPEED_ASKS, 1.0
    votes, paces = {}, []
    for i, s in zip(idx[:VOTERS], sim[:VOTERS]):
        vote = float(np.exp((s - sim[0]) / VOTE_WIDTH))
        votes[known.kinds[i]] = votes.get(known.kinds[i], 0.0) + vote
        if known.kinds[i] == "style":
            paces.append((vote, np.log(known.paces[i])))
    kind = max(votes, key=votes.get)
    adjustment = next(known.adjustments[i] for i in idx[:VOTERS] if known.kinds[i] == kind) \
        if kind == "adjustment" else ""
    voters = [(i, s) for i, s in zip(idx[:VOTERS], sim[:VOTERS])
              if known.kinds[i] == kind and known.adjustments[i] == adjustment]
    return kind, adjustment, _asked(known, voters), _pace(paces) if kind == "style" else 1.0


def _pace(paces: list[tuple[float, float]]) -> float:
    """The pace of (weight, log pace) votes; 1 within PACE_MIN of it."""
    return _paced(float(np.exp(sum(v * p for v, p in paces) / sum(v for v, _ in paces))))


def _paced(pace: float) -> float:
    """A pace, or 1 within PACE_MIN of it."""
    return pace if abs(pace - 1.0) >= PACE_MIN else 1.0


def _asked(known: KnownInstructions, voters: list[tuple[int, float]]) -> str:
    """What the voters of the kind read (row, cosine) ask for, voted as the kind is."""
    votes: dict[str, float] = {}
    for i, s in voters:
        votes[known.asks[i]] = votes.get(known.asks[i], 0.0) + float(np.exp((s - voters[0][1]) / VOTE_WIDTH))
    return max(votes, key=votes.get)
