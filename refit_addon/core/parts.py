"""Which body parts an instruction moves (and whether it restyles the whole motion), and
holding the others on the source.

"Raise the right hand higher" names the right arm: the rest of the body should stay as it
was, exactly, not a centimetre or two off where the network happened to drift (the model
card's "parts free" rows). Three pieces:

- ``PartPredictor``: the instruction's sentence vector -> for each of the 28 keypoints, the
  probability that the edit moves it, trained on the training instructions and the masks
  of the samples they came with (``training/parts.py``); a style names the whole body,
  an arm gesture the arm (and 30% of the time the upper body), "walk slower" everything;
- ``read_instructions``: its reading of an instruction averaged with that of the mirrored
  instruction, mirrored back, mapped to how much of the edit each keypoint takes, and held
  less the less the instruction is like any it was trained on (``familiarity``);
- ``hold_parts``: the edited keypoints rebuilt bone by bone down the skeleton, each bone
  from the edit where its keypoint moves and from the source where it does not.

The predictor has one more output: whether the instruction restyles the whole motion, a
style ("walk like an old man") or its speed ("do it slower"), rather than scaling one
quantity ("raise the right hand higher"); ``read_instructions`` reads it too. Classifier-free
guidance extrapolates the change linearly: that scales a raised arm, but three times the
difference between two styles, or between two phases of a slowed walk, is neither (feet
slide and sink), so the engine guides a speed, and a style's pelvis and legs, at a third of
w, 1 at the default (engine.py).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from . import WEIGHTS_DIR
from . import keypoints as kp
from .canonical import facing_angle, yaw_matrix
from .model import load_checkpoint, save_checkpoint
from .text import TextEncoder, mirror_text

PARTS_PATH = WEIGHTS_DIR / "part_predictor.safetensors"
#: Probabilities at or below HELD are held exactly, at or above MOVED are the edit exactly,
#: linear between; lopsided, because holding a part the user named loses their edit.
HELD, MOVED = 0.05, 0.5
#: Cosine similarity to the nearest training instruction below which the predictor is not
#: trusted at all (everything moves), above which fully (model card, part predictor).
UNFAMILIAR, FAMILIAR = 0.7, 0.85
#: The output that says the instruction restyles the whole motion, after the 28 keypoints'.
RESTYLE = kp.NUM_KEYPOINTS


@dataclass
class PartPredictorConfig:
    text_dim: int = 384
    hidden: int = 256
    dropout: float = 0.1
    known: int = 0          # training instructions kept to tell familiar text from unfamiliar


class PartPredictor(nn.Module):
    """Sentence vectors (B, text_dim) -> logits (B, 29): that the edit moves each keypoint,
    then that it restyles the whole motion (``RESTYLE``).

    The vectors are standardized per dimension first (statistics of the training
    instructions): "left" and "right" move a sentence vector only a little, and the
    predictor has to tell them apart."""

    def __init__(self, config: PartPredictorConfig = PartPredictorConfig()):
        super().__init__()
        self.config = config
        self.register_buffer("text_mean", torch.zeros(config.text_dim))
        self.register_buffer("text_std", torch.ones(config.text_dim))
        self.register_buffer("known", torch.zeros(config.known, config.text_dim))   # unit vectors
        self.net = nn.Sequential(nn.Linear(config.text_dim, config.hidden), nn.GELU(), nn.Dropout(config.dropout),
                                 nn.Linear(config.hidden, RESTYLE + 1))

    def set_text_statistics(self, text: torch.Tensor) -> None:
        self.text_mean.copy_(text.mean(0))
        self.text_std.copy_(text.std(0).clamp(min=1e-4))

    def forward(self, text: torch.Tensor) -> torch.Tensor:
        return self.net((text - self.text_mean) / self.text_std)

    @torch.no_grad()
    def probabilities(self, text: torch.Tensor) -> np.ndarray:
        """(B, 29): per keypoint, then ``RESTYLE``."""
        return torch.sigmoid(self(text.float())).double().numpy()

    @torch.no_grad()
    def familiarity(self, text: torch.Tensor) -> np.ndarray:
        """(B,) cosine similarity of each sentence vector to the nearest known instruction."""
        return (text.float() @ self.known.float().T).max(dim=1).values.double().numpy()


def moves_from_probabilities(p: np.ndarray) -> np.ndarray:
    """(..., 28) in [0, 1]: 0 = hold on the source, 1 = take the edit; confident
    probabilities (outside HELD..MOVED) are exactly 0 or 1."""
    return np.clip((np.asarray(p) - HELD) / (MOVED - HELD), 0.0, 1.0)


def read_instructions(predictor: PartPredictor, encoder: TextEncoder,
                      texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Per instruction, (N, 28) how much of the edit each keypoint takes and (N,) in [0, 1] how
    surely it restyles the motion, from one reading.

    The probabilities are averaged with the mirror image of the mirrored instruction's: the
    training set holds every instruction with its mirror, so this is what the data says, and
    it makes an instruction without a side ("bend forward") treat both sides alike (alone,
    the network held most of the left arm and moved the right). An instruction unlike the
    training ones (``familiarity`` under FAMILIAR) is held less, down to not at all.

    Restyling is 1 from probability 0.75 up and 0 at 0.25 and below, and not discounted for
    unfamiliar text, unlike the hold: the instructions a user writes name a motion ("walk
    slower" is 0.75 alike to "walk", 0.70 to "move faster"), which a reading of "move slower"
    without it would miss, and a wrong reading only guides an edit less, where a wrong hold
    loses it."""
    mirrored = [mirror_text(t.lower()) for t in texts]
    vectors = torch.from_numpy(encoder.encode(list(texts) + mirrored))
    p = predictor.probabilities(vectors)
    p, p_mirror = p[:len(texts)], p[len(texts):]
    p_mirror = np.concatenate([p_mirror[:, :RESTYLE][:, kp.MIRROR_PERMUTATION], p_mirror[:, RESTYLE:]], axis=1)
    p = 0.5 * (p + p_mirror)
    trust = np.clip((predictor.familiarity(vectors[:len(texts)]) - UNFAMILIAR) / (FAMILIAR - UNFAMILIAR), 0.0, 1.0)
    moves = 1.0 - trust[:, None] * (1.0 - moves_from_probabilities(p[:, :RESTYLE]))
    return moves, np.clip((p[:, RESTYLE] - 0.25) / 0.5, 0.0, 1.0)


def save_part_predictor(path: str | Path, model: PartPredictor, text_encoder: str, extra: dict | None = None) -> None:
    save_checkpoint(path, {"parts": model}, {"parts": asdict(model.config)},
                    {"text_encoder": text_encoder, **(extra or {})}, fp16=True)


def load_part_predictor(path: str | Path = PARTS_PATH) -> tuple[PartPredictor, dict]:
    """(model in eval mode, metadata); the metadata names the text encoder it reads."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"part predictor not found at {path}; train it with scripts/train_parts.py")
    states, meta = load_checkpoint(path)
    model = PartPredictor(PartPredictorConfig(**meta["config"]["parts"]))
    model.load_state_dict(states["parts"])
    return model.eval().requires_grad_(False), meta


def hold_parts(source: np.ndarray, edited: np.ndarray, moves: np.ndarray) -> np.ndarray:
    """(T, 28, 3) model-space keypoints (Y up): ``edited`` where ``moves`` (T, 28) is 1,
    the source's pose where it is 0.

    Rebuilt from the pelvis down: the pelvis blends between source and edit; every other
    keypoint hangs off its rebuilt parent by a bone vector that blends the edit's with the
    source's. A held bone is the source's turned by the yaw the edit gave the body, as far
    as the pelvis moves: a swapped-in walk that turns left carries the held upper body round
    with it, while an arm edit (pelvis held) leaves the rest of the body the source's pose.
    Where the edit equals the source, so does the result."""
    source, edited = np.asarray(source, np.float64), np.asarray(edited, np.float64)
    m = np.asarray(moves, np.float64)[..., None]                       # (T, 28, 1)
    turn = m[:, 0, 0] * _wrapped(facing_angle(edited) - facing_angle(source))
    rotation = yaw_matrix(turn)                                         # (T, 3, 3)
    out = np.empty_like(edited)
    out[:, 0] = source[:, 0] + m[:, 0] * (edited[:, 0] - source[:, 0])
    for j, parent in enumerate(kp.KEYPOINT_PARENTS[1:], start=1):
        held = np.einsum("tij,tj->ti", rotation, source[:, j] - source[:, parent])
        out[:, j] = out[:, parent] + m[:, j] * (edited[:, j] - edited[:, parent]) + (1 - m[:, j]) * held
    return out


#: The keypoints of the legs: left as the edit (and the foot lock) put them, see below.
_LEGS = frozenset(kp.KEYPOINT_INDEX[f"{side}_{n}"] for side in ("left", "right")
                  for n in ("hip", "knee", "ankle", "foot"))


def with_source_bone_lengths(source: np.ndarray, edited: np.ndarray) -> np.ndarray:
    """(T, 28, 3) ``edited`` with each bone of the spine, head and arms pointing where the edit
    points it and as long as the source's bone on that frame, rebuilt from the pelvis out.

    The network moves keypoints, not bones: on poses far from its training (a dance with an
    arm raised overhead) it stretched a forearm to 63 cm or shrank it to 5 (the rig's: 26), and
    no rig can follow that: the fit missed the hand by up to 49 cm. The legs are not rebuilt
    that way: from the hip down it moved the feet the foot lock had planted. Their hips, ankles
    and feet stay where the edit has them, and each knee is placed where the source's thigh
    and shin reach both (``_knees_between``): with shins shorter than the rig's, the fit kept
    the feet and lifted the pelvis, or sank the feet, and an old man's stoop was lost (model
    card, "Design choices, measured")."""
    source, edited = np.asarray(source, np.float64), np.asarray(edited, np.float64)
    out = edited.copy()
    for j, parent in enumerate(kp.KEYPOINT_PARENTS[1:], start=1):
        if j in _LEGS:
            continue
        vec = edited[:, j] - edited[:, parent]
        length = np.linalg.norm(source[:, j] - source[:, parent], axis=-1, keepdims=True)
        norm = np.linalg.norm(vec, axis=-1, keepdims=True)
        held = source[:, j] - source[:, parent]
        out[:, j] = out[:, parent] + np.where(norm > 1e-9, vec * length / np.maximum(norm, 1e-12), held)
    for side in ("left", "right"):
        hip, knee, ankle = (kp.KEYPOINT_INDEX[f"{side}_{n}"] for n in ("hip", "knee", "ankle"))
        out[:, knee] = _knees_between(source[:, [hip, knee, ankle]], edited[:, [hip, knee, ankle]])
    return out


def _knees_between(source: np.ndarray, edited: np.ndarray) -> np.ndarray:
    """(T, 3) knees for the edit's hips and ankles (T, 3 = hip, knee, ankle, 3) at the source's
    thigh and shin lengths, bent the way the edit bends them (the source's way for a straight
    edited leg). A hip-to-ankle distance the two cannot span straightens the leg towards the
    ankle; a leg whose lengths are the source's already, or that neither pose bends, keeps its
    knee exactly."""
    thigh, shin = (np.linalg.norm(source[:, b] - source[:, a], axis=-1) for a, b in ((0, 1), (1, 2)))
    hip, knee, ankle = edited[:, 0], edited[:, 1], edited[:, 2]

    def off_the_line(h, k, a):   # the knee's offset from the hip-ankle line, its length, the line, its length
        reach = np.linalg.norm(a - h, axis=-1, keepdims=True)
        line = (a - h) / np.maximum(reach, 1e-12)
        off = (k - h) - ((k - h) * line).sum(-1, keepdims=True) * line
        return off, np.linalg.norm(off, axis=-1, keepdims=True), line, reach[:, 0]

    off, size, along_leg, distance = off_the_line(hip, knee, ankle)
    source_off, source_size, _, _ = off_the_line(source[:, 0], source[:, 1], source[:, 2])
    direction = np.where(size > 1e-6, off / np.maximum(size, 1e-12), source_off / np.maximum(source_size, 1e-12))
    span = np.clip(distance, np.abs(thigh - shin) + 1e-9, thigh + shin - 1e-9)
    to_knee = (thigh ** 2 - shin ** 2 + span ** 2) / (2 * span)            # along the hip-ankle line
    height = np.sqrt(np.maximum(thigh ** 2 - to_knee ** 2, 0.0))
    placed = hip + to_knee[:, None] * along_leg + height[:, None] * direction
    same = (np.abs(np.linalg.norm(knee - hip, axis=-1) - thigh) < 1e-6) & \
        (np.abs(np.linalg.norm(ankle - knee, axis=-1) - shin) < 1e-6)
    no_bend = (size[:, 0] <= 1e-6) & (source_size[:, 0] <= 1e-6)
    return np.where((same | no_bend)[:, None], knee, placed)


WHOLE_BODY = "the whole body"   # what describe_moves says when every group moves

#: The groups a report names, in the order it names them.
_NAMED_GROUPS = (("the torso and head", "torso_head"), ("the left arm", "left_arm"), ("the right arm", "right_arm"),
                 ("the left leg", "left_leg"), ("the right leg", "right_leg"))


def describe_moves(moves: np.ndarray) -> str:
    """(28,) moves -> what an animator reads: "the right arm", "both legs", "the whole body"."""
    moves = np.asarray(moves)
    named = [name for name, part in _NAMED_GROUPS if moves[kp.part_mask(part) > 0].mean() >= 0.5]
    if len(named) == len(_NAMED_GROUPS) or not named:
        return WHOLE_BODY if named else "no body part"
    for side_a, side_b, both in (("the left arm", "the right arm", "both arms"),
                                 ("the left leg", "the right leg", "both legs")):
        if side_a in named and side_b in named:
            named[named.index(side_a)] = both
            named.remove(side_b)
    return " and ".join(named) if len(named) < 3 else ", ".join(named[:-1]) + " and " + named[-1]


def _wrapped(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi
