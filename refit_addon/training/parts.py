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
"""

from __future__ import annotations

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.parts import PartPredictor, PartPredictorConfig
from ..core.text import mirror_text
from . import adjustments, cutmix
from .instructions import instructions_for
from .motion_cache import MotionCache, instruction_cases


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


def part_targets(cache: MotionCache) -> tuple[list[str], np.ndarray]:
    """Every instruction the cache's samples carry a mask for, and that mask (N, 28)."""
    union: dict[str, np.ndarray] = {}
    for case in sorted(instruction_cases(cache.clips, cache.pairs, cache.segments)):
        mask = case_mask(case)
        if mask is None:
            continue
        for text in instructions_for(case):
            for string, m in ((text, mask), (mirror_text(text), mask[kp.MIRROR_PERMUTATION])):
                union[string] = np.maximum(union.get(string, m), m)
    strings = sorted(union)
    return strings, np.stack([union[s] for s in strings]).astype(np.float32)


def train_part_predictor(embeddings: torch.Tensor, masks: torch.Tensor, steps: int = 2000, batch: int = 512,
                         lr: float = 1e-3, seed: int = 0,
                         config: PartPredictorConfig = PartPredictorConfig()) -> PartPredictor:
    """Fit sentence vectors (N, D) to masks (N, 28): binary cross-entropy on the soft
    targets, minibatches, AdamW. Returns the model in eval mode."""
    generator = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    model = PartPredictor(config)
    model.set_text_statistics(embeddings)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-2)
    model.train()
    for _ in range(steps):
        rows = torch.randint(len(embeddings), (batch,), generator=generator)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(model(embeddings[rows]), masks[rows])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return model.eval().requires_grad_(False)
