"""Benchmark metrics for motion edits: what scripts/evaluate.py reports per task and method.

Definitions follow the MotionFix / TMR evaluation code the paper uses (appendix C.3, C.6 and
Table A1), plus the edit-specific measures a keypoint editor can be held to:

- edit accuracy: MPJPE (cm) to the ground-truth target on the edited joints (the mask)
  over the edited frames; preservation: the same on the joints outside the mask. There the
  target is the source, except where an edit carries the rest of the body along (a
  lower-body replacement with a run moves the upper body metres along the new path), so
  the target, not the source, says what "preserved" means;
- fine-grained success: the measured quantity moved the asked way by at least half the
  asked amount (factors compared as logarithms, so 2x and 0.5x are equally far from 1);
- foot skating: feet (joints 10, 11) at 20 fps, Z up; contact = down (below 5 cm and not in a
  swing: ``core.feet.put_down``) in both adjacent frames; skating = contact and horizontal
  speed > 0.5 m/s; share of frames where either skates (``core.rigspace.foot_sliding``);
- jitter: mean acceleration magnitude of the edit over the source's (1 = as smooth);
- retrieval: cosine similarity of edited vs source (E2S) or target (E2T) embeddings, rank of
  the true pair in its row, in batches of 32 under a fixed shuffle; R@k = share with rank
  < k, AvgR = mean rank + 1; FID between embedding Gaussians of edited and target motions.

Motions are (T, 28, 3) Blender world (Z up), metres, at 10 fps unless a function says otherwise.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from ..core import keypoints as kp
from ..core.rigspace import foot_sliding
from . import adjustments
from .evaluation import AdjustmentSpec, Triplet

FEET = (kp.KEYPOINT_INDEX["left_foot"], kp.KEYPOINT_INDEX["right_foot"])
PELVIS = kp.KEYPOINT_INDEX["pelvis"]
HORIZONTAL = np.array([1.0, 1.0, 0.0])   # Blender world, Z up
RANKS_AT = (1, 2, 3)
DIFFERS_M = 1e-4   # a target frame farther than this from the source is an edited frame


def mpjpe_cm(a: np.ndarray, b: np.ndarray, joints: np.ndarray | None = None) -> float:
    """Mean per-joint position error in cm over all frames of ``joints`` (bool (28,); None: all)."""
    err = np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1)   # (T, 28)
    if joints is not None:
        err = err[:, np.asarray(joints, bool)]
    return float(err.mean() * 100) if err.size else float("nan")


def pose_cm(a: np.ndarray, b: np.ndarray, joints: np.ndarray | None = None) -> float:
    """``mpjpe_cm`` with both bodies over the same spot each frame (pelvis's horizontal
    position removed): how the body moves, apart from where it goes. Two takes of one content
    walk different paths, which ``mpjpe_cm`` counts in full."""
    a, b = (np.asarray(x, np.float64) for x in (a, b))
    return mpjpe_cm(a - a[:, PELVIS, None] * HORIZONTAL, b - b[:, PELVIS, None] * HORIZONTAL, joints)


def foot_skating_ratio(joints: np.ndarray, fps: float = 10.0) -> float:
    """Share of 20 fps frame steps in which a foot on the ground slides faster than 0.5 m/s."""
    return foot_sliding(np.asarray(joints)[:, FEET], fps, ground=0.0)    # the training data's floor is Z = 0


def mean_acceleration(joints: np.ndarray, fps: float = 10.0) -> float:
    """Mean |second difference| over joints and frames, m/s^2."""
    x = np.asarray(joints, np.float64)
    return float(np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).mean() * fps ** 2)


def jitter_ratio(edited: np.ndarray, source: np.ndarray, fps: float = 10.0) -> float:
    """Mean acceleration of ``edited`` over that of ``source``: 1 when the edit is as smooth."""
    return mean_acceleration(edited, fps) / max(mean_acceleration(source, fps), 1e-9)


def fine_success(spec: AdjustmentSpec, source: np.ndarray, edited: np.ndarray) -> bool:
    """Did the edit move the adjusted quantity the asked way by at least half the asked amount?"""
    achieved, asked = spec.achieved(source, edited), spec.asked
    if adjustments.KINDS[spec.kind].relative:   # factors: compare log-ratios
        if achieved <= 0:
            return False
        achieved, asked = np.log(achieved), np.log(asked)
    return bool(np.sign(achieved) == np.sign(asked) and abs(achieved) >= 0.5 * abs(asked))


def part_success(triplet: Triplet, edited: np.ndarray) -> bool:
    """Does a body-part edit look more like its donor's action than the source? The part's pose
    (``pose_cm``, on the frames the target leaves the source) nearer the target's than the
    source's: the network picks its own timing, so a per-frame distance within some share of the
    source's would count a wave half a second late as a miss."""
    first, last = edit_range(triplet)
    frames, inside = slice(first, last + 1), triplet.mask > 0
    return pose_cm(edited[frames], triplet.target[frames], inside) < pose_cm(edited[frames], triplet.source[frames],
                                                                            inside)


def explained_share(predicted, actual, context: int) -> float:
    """R² of a predicted residual (B, W, F) against the actual one on the new frames (after
    ``context``): 1 = the whole change, 0 = no nearer than the source (a zero residual)."""
    error = (np.asarray(predicted) - np.asarray(actual))[:, context:]
    energy = np.square(np.asarray(actual)[:, context:]).sum()
    return float(1.0 - np.square(error).sum() / energy) if energy > 0 else float("nan")


def retrieval_ranks(queries: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(N,) 0-based rank of keys[i] among all keys by cosine similarity to queries[i]."""
    q = queries / np.linalg.norm(queries, axis=1, keepdims=True)
    k = keys / np.linalg.norm(keys, axis=1, keepdims=True)
    sim = q @ k.T
    return (sim > np.diag(sim)[:, None]).sum(axis=1)


def retrieval_scores(queries: np.ndarray, keys: np.ndarray, batch: int = 32, seed: int = 0) -> dict[str, float]:
    """R@1/2/3 (%) and AvgR of queries[i] -> keys[i] in shuffled batches of ``batch``.

    As TMR's protocol: a fixed permutation, full batches only (the remainder is left out),
    one batch of everything when there are fewer than ``batch`` pairs.
    """
    n = len(queries)
    order = np.random.default_rng(seed).permutation(n)
    size = min(batch, n)
    ranks = np.concatenate([retrieval_ranks(queries[c], keys[c])
                            for c in (order[i:i + size] for i in range(0, n - size + 1, size))])
    out = {f"R@{k}": float((ranks < k).mean() * 100) for k in RANKS_AT}
    out["AvgR"] = float(ranks.mean() + 1)
    return out


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """FID between Gaussians fitted to embeddings ``a`` (N, D) and ``b`` (M, D)."""
    mu_a, mu_b = a.mean(axis=0), b.mean(axis=0)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root = linalg.sqrtm(cov_a @ cov_b).real
    return float(max(((mu_a - mu_b) ** 2).sum() + np.trace(cov_a + cov_b - 2 * root), 0.0))


def diversity(embeddings: np.ndarray) -> float:
    """Mean distance between every two embeddings of a set (Table A1's "Diversity")."""
    d = np.linalg.norm(embeddings[:, None] - embeddings[None], axis=-1)
    n = len(embeddings)
    return float(d.sum() / max(n * (n - 1), 1))


def paired_difference(a, b) -> tuple[float, float]:
    """Mean and standard error over triplets of a - b, two methods' per-triplet errors on the
    same triplets. A task's mean error is ruled by a few long walks (a style triplet's Edit
    ran from 4 to 118 cm), so two methods' means differ by less than either varies; the
    per-triplet difference says whether one is really closer."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    d = d[np.isfinite(d)]                  # triplets where the measure applies to both
    if not len(d):
        return float("nan"), float("nan")
    se = d.std(ddof=1) / np.sqrt(len(d)) if len(d) > 1 else np.nan
    return float(d.mean()), float(se)


def edit_range(triplet: Triplet) -> tuple[int, int]:
    """First and last frame the editor is asked to change: where the target leaves the source
    (and the adjustment's measured frames); the whole clip when nothing differs (keep)."""
    moved = np.linalg.norm(triplet.target - triplet.source, axis=-1).max(axis=1) > DIFFERS_M
    frames = np.flatnonzero(moved)
    if triplet.adjustment is not None:
        begin, end = triplet.adjustment.frames
        frames = np.concatenate([frames, [begin, end - 1]])
    if not len(frames):
        return 0, len(triplet.source) - 1
    return int(frames.min()), int(frames.max())


def score(triplets: list[Triplet], edited: list[np.ndarray], embeddings: dict[str, np.ndarray],
          batch: int = 32, seed: int = 0) -> dict:
    """The metrics of one method on one task's triplets (means over triplets).

    ``embeddings``: "edited", "source" and "target" (N, D) rows in triplet order. Metrics
    that do not apply (preservation when every joint may move, success outside the
    fine-grained task) are NaN. Jitter and skating look at the edited frames and one more on
    each side, so a pop where an edit starts or ends counts.
    """
    rows = {"edit_cm": [], "pose_cm": [], "keep_cm": [], "skate": [], "jitter": [], "success": []}
    kinds: dict[str, list[bool]] = {}
    for t, out in zip(triplets, edited):
        first, last = edit_range(t)
        frames = slice(first, last + 1)
        near = slice(max(first - 1, 0), last + 2)
        inside = t.mask > 0
        rows["edit_cm"].append(mpjpe_cm(out[frames], t.target[frames], inside))
        rows["pose_cm"].append(pose_cm(out[frames], t.target[frames], inside))
        rows["keep_cm"].append(mpjpe_cm(out[frames], t.target[frames], ~inside))
        rows["skate"].append(foot_skating_ratio(out[near]))
        rows["jitter"].append(jitter_ratio(out[near], t.source[near]))
        if t.adjustment is not None:
            ok = fine_success(t.adjustment, t.source, out)
            rows["success"].append(ok)
            kinds.setdefault(t.adjustment.kind, []).append(ok)
    out = {"n": len(triplets)}
    for key, values in rows.items():
        values = np.asarray(values, np.float64)
        values = values[np.isfinite(values)]
        out[key] = float(values.mean() * (100 if key == "success" else 1)) if len(values) else float("nan")
    out["success_by_kind"] = {k: float(np.mean(v) * 100) for k, v in sorted(kinds.items())}
    out["edit_cm_each"] = [float(v) for v in rows["edit_cm"]]
    out["pose_cm_each"] = [float(v) for v in rows["pose_cm"]]
    out["keep_cm_each"] = [float(v) for v in rows["keep_cm"]]   # NaN where every joint may move
    e, s, g = embeddings["edited"], embeddings["source"], embeddings["target"]
    out["fid"] = frechet_distance(e, g)
    out["diversity"] = diversity(e)
    out["E2S"] = retrieval_scores(e, s, batch, seed)
    out["E2T"] = retrieval_scores(e, g, batch, seed)
    return out
