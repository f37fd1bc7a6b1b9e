"""The training cache: all shared mocap on the ReFit body at 10 fps, in one compact file.

``build_cache`` (scripts/prepare_data.py; a few minutes) reads every clip once and
- resamples it to 10 fps (slerp of bone rotations, linear positions) and retargets it onto
  the ReFit body (``posefit.retarget_to_refit``): world deltas (T, 22) as float16
  quaternions plus the pelvis path, scaled by the leg-length ratio so strides fit the new
  legs, and lifted so the feet stand on the ground;
- pairs Bandai takes of one content in different styles (same sub-dataset, same split) and
  time-aligns each pair (``alignment``);
- finds MotionCutMix donor segments (``cutmix.donor_segments``) and kick peaks
  (``adjustments.kick_peaks``);
- lists every instruction the generators can produce, for the trainer to embed once.
Normalization stats are fitted afterwards on sampled training windows
(``sampler.fit_normalization``) and stored in the same index.

On disk: ``motion.npz`` (frames and pair paths) and ``index.json`` (everything else).
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.bvh import BvhMotion
from ..core.canonical import NormalizationStats, resample, resample_quaternions
from ..core.datasets import BANDAI, DATASETS, ClipInfo, iter_clips
from ..core.feet import standing_lift
from ..core.posefit import retarget_to_refit
from ..core.rigmaps import KeypointRig
from ..core.rotations import make_sign_continuous, matrix_to_quaternion, quaternion_to_matrix
from ..core.splits import split_of
from . import adjustments, alignment, body, cutmix, instructions

FPS = adjustments.FPS
FORMAT_VERSION = 1
STYLE_PARTNERS = 3  # target takes drawn per source take and other style


@dataclass(frozen=True)
class ClipRecord:
    """One clip in the cache: its labels and where its frames are."""

    dataset: str
    name: str
    content: str
    style: str | None
    take: int
    license: str
    source_fps: float
    split: str
    start: int        # first row in the frame table
    n_frames: int     # at 10 fps
    description: str

    @property
    def subset(self) -> str:
        """Bandai's sub-dataset ("dataset-1"), CMU's subject ("005"): pairs never cross it."""
        return self.name.split("_")[0]

    @property
    def frames(self) -> slice:
        return slice(self.start, self.start + self.n_frames)


@dataclass
class MotionCache:
    """Everything the sampler reads; see the module docstring."""

    clips: list[ClipRecord]
    quats: np.ndarray          # (N, 22, 4) float16 world deltas (w, x, y, z), sign-continuous per clip
    roots: np.ndarray          # (N, 3) float32 pelvis, Blender world, metres
    pairs: np.ndarray          # (P, 3) int64: source clip, target clip, offset of its path in `paths`
    paths: np.ndarray          # (sum of source lengths,) float32 target frame for each source frame
    segments: list[tuple[int, int, int, str, str]]   # donor (clip, begin, end, action, side)
    kicks: list[tuple[int, int, str]]                # (clip, peak frame, side)
    instructions: list[str]
    stats: NormalizationStats | None = None

    def save(self, folder: Path) -> None:
        """Write both files; each replaces its old version at once, so a reader never sees half a file."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        with open(folder / "motion.npz.tmp", "wb") as f:
            np.savez_compressed(f, quats=self.quats, roots=self.roots, pairs=self.pairs, paths=self.paths)
        index = {"version": FORMAT_VERSION, "fps": FPS, "clips": [asdict(c) for c in self.clips],
                 "segments": self.segments, "kicks": self.kicks, "instructions": self.instructions,
                 "stats": self.stats.to_dict() if self.stats else None}
        (folder / "index.json.tmp").write_text(json.dumps(index))
        os.replace(folder / "motion.npz.tmp", folder / "motion.npz")
        os.replace(folder / "index.json.tmp", folder / "index.json")

    @classmethod
    def load(cls, folder: Path) -> "MotionCache":
        folder = Path(folder)
        index = json.loads((folder / "index.json").read_text())
        if index.get("version") != FORMAT_VERSION:
            raise ValueError(f"{folder} holds cache format {index.get('version')}, this code reads "
                             f"{FORMAT_VERSION}: rebuild it with scripts/prepare_data.py")
        arrays = np.load(folder / "motion.npz")
        return cls([ClipRecord(**c) for c in index["clips"]], arrays["quats"], arrays["roots"], arrays["pairs"],
                   arrays["paths"], [tuple(s) for s in index["segments"]], [tuple(k) for k in index["kicks"]],
                   index["instructions"],
                   NormalizationStats.from_dict(index["stats"]) if index["stats"] else None)

    def path(self, pair: int) -> np.ndarray:
        """Target frame (fractional) for every frame of pair ``pair``'s source clip."""
        source, _, offset = self.pairs[pair]
        return self.paths[offset: offset + self.clips[source].n_frames]

    def clip_motion(self, clip: int) -> tuple[np.ndarray, np.ndarray]:
        """World deltas (T, 22, 3, 3) float64 and pelvis (T, 3) of one clip."""
        rows = self.clips[clip].frames
        return quaternion_to_matrix(self.quats[rows].astype(np.float64)), self.roots[rows].astype(np.float64)


# ---------------------------------------------------------------------------------------------
# Building


def _leg_length(rig: KeypointRig) -> float:
    p = dict(zip(kp.KEYPOINT_NAMES, rig.rest_keypoints()))
    return float(np.mean([np.linalg.norm(p[f"{s}_hip"] - p[f"{s}_knee"])
                          + np.linalg.norm(p[f"{s}_knee"] - p[f"{s}_ankle"]) for s in ("left", "right")]))


_REFIT_LEG = _leg_length(body.REFIT)


def clip_on_refit(motion: BvhMotion) -> tuple[np.ndarray, np.ndarray]:
    """One clip on the ReFit body at 10 fps: world deltas (T, 22, 3, 3) and pelvis (T, 3).

    The pelvis path is the source's scaled by ReFit leg length / source leg length (so a
    stride takes as many leg lengths as before: no skating), then lifted so that the lower
    foot touches the ground in most frames (its 10th percentile height = the rest height).
    """
    rig = KeypointRig.from_skeleton(motion.skeleton)
    rot, pos = motion.world_transforms()
    quats = resample_quaternions(make_sign_continuous(matrix_to_quaternion(rot)), motion.fps, FPS)
    deltas = retarget_to_refit(rig, quaternion_to_matrix(quats), motion.skeleton.names)
    pelvis = resample(pos[:, motion.skeleton.index(rig.bone_names[0])], motion.fps, FPS)
    root = pelvis * (_REFIT_LEG / _leg_length(rig))
    joints = body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root)).numpy()
    root[:, 2] += standing_lift(joints)
    return deltas, root


def _style_pairs(clips: list[ClipRecord], rng: np.random.Generator) -> list[tuple[int, int]]:
    """(source, target) Bandai clips: same sub-dataset, content and split, different style."""
    groups: dict[tuple, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for i, c in enumerate(clips):
        if c.dataset == BANDAI:
            groups[(c.subset, c.content, c.split)][c.style].append(i)
    pairs = []
    for by_style in groups.values():
        for style, sources in by_style.items():
            for s in sources:
                for other, targets in by_style.items():
                    fits = [t for t in targets if other != style
                            and alignment.can_align(clips[s].n_frames, clips[t].n_frames)]
                    chosen = rng.choice(len(fits), min(STYLE_PARTNERS, len(fits)), replace=False) if fits else []
                    pairs += [(s, fits[k]) for k in sorted(chosen)]
    return pairs


def instruction_cases(clips: list[ClipRecord], pairs, segments) -> set[tuple]:
    """Every instruction case (``instructions.instructions_for``) the sampler can meet in a cache."""
    cases = {("keep",)} | set(instructions.fine_cases())
    cases |= {("style", clips[s].style, clips[t].style, clips[s].content) for s, t, *_ in pairs}
    cases |= {("part", action, side) for *_, action, side in segments}
    return cases


def all_instructions(clips: list[ClipRecord], pairs, segments) -> list[str]:
    """Every instruction the sampler can draw from this cache, closed under mirroring."""
    return instructions.closed_under_mirroring(
        s for case in instruction_cases(clips, pairs, segments) for s in instructions.instructions_for(case))


def build_cache(data_dir, datasets=DATASETS, names=None, log: Callable[[str], None] = print) -> MotionCache:
    """Read and retarget every clip of the shared data, then ``assemble`` the cache."""
    clips = ((info, *clip_on_refit(motion)) for info, motion in iter_clips(data_dir, datasets, names))
    return assemble(clips, log)


def assemble(clips: Iterable[tuple[ClipInfo, np.ndarray, np.ndarray]],
             log: Callable[[str], None] = print) -> MotionCache:
    """The cache of clips already on the ReFit body at 10 fps, given as (info, world deltas
    (T, 22, 3, 3), pelvis (T, 3)): pairs, donors, kicks and instructions (stats left unset)."""
    records, quats, roots, joints = [], [], [], []
    start = 0
    for info, deltas, root in clips:
        records.append(ClipRecord(info.dataset, info.name, info.content, info.style, info.take, info.license,
                                  float(info.fps), split_of(info.dataset, info.name), start, len(root),
                                  info.description))
        start += len(root)
        quats.append(make_sign_continuous(matrix_to_quaternion(deltas)).astype(np.float16))
        roots.append(root.astype(np.float32))
        joints.append(body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root)).numpy())
        if len(records) % 250 == 0:
            log(f"  {len(records)} clips read")
    log(f"{len(records)} clips, {start} frames at {FPS:g} fps")

    pair_list = _style_pairs(records, np.random.default_rng(0))
    features = [alignment.alignment_features(j, FPS) for j in joints]
    paths = alignment.align_pairs([features[s] for s, _ in pair_list], [features[t] for _, t in pair_list])
    offsets = np.cumsum([0] + [len(p) for p in paths])[:-1]
    pairs = np.array([(s, t, o) for (s, t), o in zip(pair_list, offsets)], np.int64).reshape(-1, 3)
    log(f"{len(pairs)} style pairs aligned")

    segments = [(i, b, e, action, side) for i, c in enumerate(records) if c.dataset == BANDAI
                for b, e, action, side in cutmix.donor_segments(c.content, joints[i])]
    kicks = [(i, f, side) for i, j in enumerate(joints) for f, side in adjustments.kick_peaks(j)]
    log(f"{len(segments)} donor segments, {len(kicks)} kick peaks")
    return MotionCache(records, np.concatenate(quats), np.concatenate(roots), pairs,
                       np.concatenate(paths).astype(np.float32) if paths else np.zeros(0, np.float32),
                       segments, kicks, all_instructions(records, pair_list, segments))
