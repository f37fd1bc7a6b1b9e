"""Training the part predictor (core/parts.py): which keypoints each instruction moves.

Its targets are the masks the training samples carry (sampler.py): for every instruction
of the cache, the keypoints the samples drawn with it may move. Within a case the mask is
the share of its samples that move each keypoint; a string that several cases produce
gets the most any of them moves ("kick much higher" is said of either leg, so both may
move: the network picks the leg from the motion). A style moves the whole body; a donor's
arm action its arm, or with MotionCutMix's 30% the whole upper body
(``cutmix.donor_parts``); a fine-grained adjustment its part (``adjustments.edit_mask``:
speed, crouch and stance move everything). "No change" instructions move nothing and carry
no mask, so they are left out. Mirrored strings get the mirrored mask, as mirrored samples do.
The 29th target (``core.parts.RESTYLE``) is 1 for an instruction that restyles the whole
motion: a style's, or the fine-grained speed adjustment's.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.parts import RESTYLE, PartPredictor, PartPredictorConfig
from ..core.text import mirror_text
from . import adjustments, cutmix
from .instructions import instructions_for
from .motion_cache import MotionCache, instruction_cases


#: Phrasings written by hand, none of them a template, with the part each names (None: the
#: whole body): how the predictor reads text it was not trained on (``paraphrase_scores``).
PARAPHRASES: tuple[tuple[str, str | None], ...] = (
    ("raise the right hand higher", "right_arm"), ("lift your left arm a bit more", "left_arm"),
    ("put both hands up higher", "both_arms"), ("hold the left hand up", "left_arm"),
    ("raise the left hand", "left_arm"), ("keep the right arm lower", "right_arm"),
    ("swing the arms less", "both_arms"), ("look to the right", "torso_head"), ("nod the head", "torso_head"),
    ("turn your head left", "torso_head"), ("look down", "torso_head"), ("lean back a little", "upper_body"),
    ("bend forward", "upper_body"), ("kick the right leg higher", "right_leg"), ("walk backwards", "lower_body"),
    ("walk slower", None), ("walk faster", None), ("walk like an old man", None), ("walk like a zombie", None),
    ("move like a robot", None), ("stride more energetically", None), ("bend the knees more", None),
    ("crouch lower", None), ("make the steps wider", None),
)


def paraphrase_scores(moves: np.ndarray) -> tuple[float, float]:
    """``moves`` (len(PARAPHRASES), 28) -> (share of phrasings whose part moves fully, mean
    share of the edit that reaches the keypoints outside it)."""
    full, leak = [], []
    for (_, part), m in zip(PARAPHRASES, moves):
        named = kp.part_mask(part) > 0 if part else np.ones(kp.NUM_KEYPOINTS, bool)
        full.append(m[named].min() >= 0.99)
        if (~named).any():
            leak.append(m[~named].mean())
    return float(np.mean(full)), float(np.mean(leak))


def case_mask(case: tuple) -> np.ndarray | None:
    """(28,) the share of a case's samples that may move each keypoint; None for "keep"."""
    task, *args = case
    if task == "style":
        return np.ones(kp.NUM_KEYPOINTS, np.float32)
    if task == "part":
        return sum(p * kp.part_mask(part) for part, p in cutmix.donor_parts(*args)).astype(np.float32)
    if task == "fine":
        kind, _, side = args
        return adjustments.edit_mask(kind, side)
    return None


#: How a case's instructions change the motion: they restyle it (a style, a speed) or scale
#: one quantity (a fine-grained adjustment, a body part's action). Each group weighs alike in
#: training the restyle output, so the 18 speed strings count as much as 14,007 style ones.
RESTYLE_GROUPS = ("speed", "style", "scaled")


def case_group(case: tuple) -> str:
    """The ``RESTYLE_GROUPS`` entry of a case; its instructions restyle unless "scaled"."""
    if case[0] == "fine" and case[1] == "speed":
        return "speed"
    return "style" if case[0] == "style" else "scaled"


def part_targets(cache: MotionCache) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Every instruction the cache's samples carry a mask for, its targets (N, 29) (that mask,
    then 1 if it restyles) and its weight (N,) for the restyle output (``RESTYLE_GROUPS``; a
    string several groups produce goes with the first)."""
    union: dict[str, np.ndarray] = {}
    group: dict[str, int] = {}
    for case in sorted(instruction_cases(cache.clips, cache.pairs, cache.segments)):
        mask = case_mask(case)
        if mask is None:
            continue
        group_name = case_group(case)
        mask = np.append(mask, float(group_name != "scaled")).astype(np.float32)
        g = RESTYLE_GROUPS.index(group_name)
        mirrored = np.append(mask[:RESTYLE][kp.MIRROR_PERMUTATION], mask[RESTYLE])
        for text in instructions_for(case):
            for string, m in ((text, mask), (mirror_text(text), mirrored)):
                union[string] = np.maximum(union.get(string, m), m)
                group[string] = min(group.get(string, g), g)
    strings = sorted(union)
    groups = np.array([group[s] for s in strings])
    counts = np.bincount(groups, minlength=len(RESTYLE_GROUPS))
    weights = len(strings) / (np.count_nonzero(counts) * counts[groups])
    return strings, np.stack([union[s] for s in strings]).astype(np.float32), weights.astype(np.float32)


def covering_subset(embeddings: torch.Tensor, similarity: float = 0.9, chunk: int = 2048) -> torch.Tensor:
    """Indices of a subset of unit vectors (N, D) that has, for every vector, one at least
    ``similarity`` alike (greedy, in order): what the predictor keeps to know which text is
    like its training instructions, at a fraction of their number."""
    kept: list[int] = []
    covered = torch.zeros(len(embeddings), dtype=torch.bool)
    for i in range(len(embeddings)):
        if covered[i]:
            continue
        kept.append(i)
        for start in range(0, len(embeddings), chunk):
            block = embeddings[start:start + chunk]
            covered[start:start + chunk] |= block @ embeddings[i] >= similarity
    return torch.tensor(kept)


def train_part_predictor(embeddings: torch.Tensor, targets: torch.Tensor, restyle_weights: torch.Tensor | None = None,
                         steps: int = 2000, batch: int = 512, lr: float = 1e-3, seed: int = 0,
                         config: PartPredictorConfig = PartPredictorConfig()) -> PartPredictor:
    """Fit sentence vectors (N, D) to targets (N, 29): binary cross-entropy on the soft
    targets (the restyle output's weighed per string by ``restyle_weights``, default 1),
    minibatches, AdamW. Keeps a covering subset of the vectors as the known instructions.
    Returns the model in eval mode."""
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    known = embeddings[covering_subset(embeddings)]
    model = PartPredictor(replace(config, known=len(known)))
    model.known.copy_(known)
    model.set_text_statistics(embeddings)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-2)
    column = torch.ones(len(targets), targets.shape[1])
    if restyle_weights is not None:
        column[:, RESTYLE] = restyle_weights
    model.train()
    for _ in range(steps):
        rows = torch.randint(len(embeddings), (batch,), generator=generator)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(embeddings[rows]), targets[rows],
                                                                    weight=column[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval().requires_grad_(False)
