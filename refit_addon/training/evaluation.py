"""Fixed evaluation triplets: held-out source motions, their targets and instructions.

The same generators as training (``sampler.WindowSampler``'s task groups) on the test (or
val) split, seeded, without random proportions or mirroring: the ReFit body in Blender
world at 10 fps, as the evaluation script feeds the editing engine. Style, keep and
fine-grained triplets are whole clips (at most ``max_frames``); body-part triplets span the
donor's action; fine-grained ones carry an ``AdjustmentSpec`` so a model's output can be
scored with ``adjustments.change`` on the same frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import adjustments, body, cutmix
from .motion_cache import MotionCache
from .sampler import CONTEXT, WindowSampler


_TRIES = 20


@dataclass(frozen=True)
class AdjustmentSpec:
    """What a fine-grained triplet asks for and where to measure it."""

    kind: str
    side: str
    asked: float              # the instruction's amount (degrees, metres or a factor)
    frames: tuple[int, int]   # [begin, end) where the full amount applies
    measured: float           # the target's own change (equals ``asked`` unless the edit had to clamp)

    def achieved(self, source: np.ndarray, edited: np.ndarray) -> float:
        """The change an edited motion (T, 28, 3) makes, in the unit of ``asked``."""
        return adjustments.change(self.kind, source, edited, self.side, self.frames)


@dataclass(frozen=True, eq=False)
class Triplet:
    task: str                  # "style", "body_part", "fine" or "keep"
    source: np.ndarray         # (T, 28, 3) Blender world, 10 fps
    target: np.ndarray         # (T, 28, 3)
    text: str
    mask: np.ndarray           # (28,)
    composed: bool             # MotionCutMix target (the coordinator's label 1)
    clips: tuple[str, ...]     # source clip, then target take or donor clip
    adjustment: AdjustmentSpec | None = None


def evaluation_triplets(cache: MotionCache, split: str = "test", n: int = 20, seed: int = 0,
                        max_frames: int = 200) -> list[Triplet]:
    """``n`` triplets per task (per adjustment kind for "fine"), the same for the same seed."""
    sampler = WindowSampler(cache, split, mcm_ratio=0.0, seed=seed, normalize=False)
    rng = sampler.rng
    names = [c.name for c in cache.clips]
    lengths = sampler.lengths
    out: list[Triplet] = []

    def add(group, task, clips):
        for i in range(len(group.text)):
            source = body.keypoints(group.source[0][i], group.source[1][i]).numpy()
            target = body.keypoints(group.target[0][i], group.target[1][i]).numpy()
            out.append(Triplet(task, source, target, sampler.bank.strings[group.text[i]], group.mask[i],
                               group.composed, clips[i]))

    for p in rng.choice(sampler.pair_ids, min(n, len(sampler.pair_ids)), replace=False, p=sampler.pair_weights):
        s, t, _ = cache.pairs[p]
        add(sampler.style_group(np.array([p]), np.array([0]), min(lengths[s], max_frames)), "style",
            [(names[s], names[t])])

    for c in rng.choice(sampler.clip_ids, min(n, len(sampler.clip_ids)), replace=False):
        add(sampler.keep_group(np.array([c]), np.array([0]), min(lengths[c], max_frames)), "keep", [(names[c],)])

    for k in rng.choice(len(sampler.segments), min(n, len(sampler.segments)), replace=False,
                        p=sampler.segment_weights):
        out.append(body_part_triplet(sampler, int(k), rng, max_frames))

    for kind in sampler.fine_kinds:
        out += _fine_triplets(sampler, kind, n, max_frames, names)
    return out


def body_part_triplet(sampler: WindowSampler, segment: int, rng: np.random.Generator, max_frames: int = 200,
                      likeliest: bool = False) -> Triplet:
    """The donor ``segment``'s action transplanted onto a base clip ``rng`` draws, over the action
    and a context either side (at most ``max_frames``), with a part drawn as training draws it
    (``cutmix.donor_parts``) or, ``likeliest``, its likeliest part."""
    lengths = sampler.lengths
    donor, begin, end, action, side = sampler.segments[segment]
    length = int(min(max(end - begin + 2 * CONTEXT, sampler.window), lengths[donor], max_frames))
    donor_start = int(np.clip(begin - CONTEXT, 0, lengths[donor] - length))
    base = int(rng.choice(sampler.clip_ids[lengths[sampler.clip_ids] >= length]))
    base_start = int(rng.integers(0, lengths[base] - length + 1))
    options = cutmix.donor_parts(action, side)
    part = max(options, key=lambda o: o[1])[0] if likeliest else options[rng.choice(len(options),
                                                                                     p=[p for _, p in options])][0]
    group = sampler.body_part_group(np.array([base]), np.array([base_start]), [segment], np.array([donor_start]),
                                    [part], np.array([0.25]), length)
    source = body.keypoints(group.source[0][0], group.source[1][0]).numpy()
    target = body.keypoints(group.target[0][0], group.target[1][0]).numpy()
    return Triplet("body_part", source, target, sampler.bank.strings[group.text[0]], group.mask[0], group.composed,
                   (sampler.cache.clips[base].name, sampler.cache.clips[donor].name))


def _fine_triplets(sampler: WindowSampler, kind: str, n: int, max_frames: int, names) -> list[Triplet]:
    rng, lengths, spec = sampler.rng, sampler.lengths, adjustments.KINDS[kind]
    # Speed is measured as mean keypoint speed: only steady motion (locomotion) keeps it
    # comparable between the frames a source and a faster or slower target show.
    steady = np.intersect1d(sampler.speed_ids, sampler.locomotion_ids)
    ids = {"arm_swing": sampler.locomotion_ids, "speed": steady if len(steady) else sampler.speed_ids}.get(
        kind, sampler.clip_ids)
    out = []
    for i in range(n):
        for _ in range(_TRIES):  # a clip and side where some amount is exact (no clamped arm)
            if kind == "kick_height":
                clip, peak, side = sampler.kicks[int(rng.integers(len(sampler.kicks)))]
                length = int(min(lengths[clip], 48))
                start = int(np.clip(peak - length // 2, 0, lengths[clip] - length))
            else:
                clip, start, side = int(rng.choice(ids)), 0, str(rng.choice(spec.sides))
                length = int(min(lengths[clip], max_frames))
                if kind == "speed":  # a faster target needs more source frames than it has
                    length = int(min(length, (lengths[clip] - 1) / max(spec.amounts) + 1))
            joints = body.keypoints(*sampler.frames(np.array([clip]), np.arange(start, start + length)[None]))
            # The kick lifts the leg's highest frames; an edit from a clip's first frame keeps its
            # first CONTEXT frames (an earlier, higher kick there is out of the edit's reach).
            reachable = kind != "kick_height" or int(adjustments.series(kind, joints[0], side).argmax()) >= CONTEXT
            if reachable and adjustments.feasible(kind, joints, np.array([side], dtype=object)).any():
                break
        if kind in ("kick_height", "speed") or i % 2 == 0:
            profile, frames = np.ones(length), (0, length)
        else:  # a sub-range with ramps, as an edited frame range inside a clip
            ramp = 3
            begin = int(rng.integers(CONTEXT, max(CONTEXT + 1, length // 3)))
            end = int(rng.integers(max(begin + 2 * ramp + 4, 2 * length // 3), length + 1))
            profile, frames = adjustments.ramp_profile(length, begin, end, ramp), (begin + ramp, end - ramp)
        group = sampler.fine_group(np.array([kind], dtype=object), np.array([clip]), np.array([start]),
                                   np.array([side], dtype=object), profile[None])
        source = body.keypoints(*(x[0] for x in group.source)).numpy()
        target = body.keypoints(*(x[0] for x in group.target)).numpy()
        asked = float(group.amount[0])
        measured = adjustments.change(kind, source, target, side, frames)
        out.append(Triplet("fine", source, target, sampler.bank.strings[group.text[0]], group.mask[0], False,
                           (names[clip],), AdjustmentSpec(kind, side, asked, frames, measured)))
    return out
