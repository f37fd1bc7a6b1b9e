"""Time alignment of style pairs: the target frame that corresponds to each source frame.

Two takes of one content in different styles (a normal walk and an old one) run at
different paces and pause at different moments, but the model edits frame by frame, so a
style-transfer target must follow the source's timing. Dynamic time warping on
style-neutral features finds the correspondence: foot and hand heights and reach in the
body's own frame plus root speed, each standardized per clip, so a hunched posture or a
slower pace is not a mismatch, only the rhythm of steps and gestures is. The path is
source-indexed (every source frame gets exactly one target frame; the target may advance
0-3 frames per source frame), anchored at both ends (each take is a whole performance),
then smoothed into fractional target frames the sampler interpolates.
"""

from __future__ import annotations

import numpy as np

from ..core import keypoints as kp

J = kp.KEYPOINT_INDEX
MAX_STEP = 3          # target frames per source frame at most (0 = hold)
_SMOOTHING = 5        # frames of the moving average over the integer path
_CELL_BUDGET = 2e7    # cost cells per DTW batch (memory)


def alignment_features(joints: np.ndarray, fps: float) -> np.ndarray:
    """(T, 28, 3) Blender-world keypoints -> (T, 11) standardized rhythm features.

    Feet and hands relative to the pelvis in the body's heading frame (height, forward,
    lateral reach), pelvis height and horizontal speed.
    """
    across = joints[:, J["left_hip"], :2] - joints[:, J["right_hip"], :2]
    left = across / np.linalg.norm(across, axis=-1, keepdims=True).clip(1e-9)
    forward = np.stack([left[:, 1], -left[:, 0]], -1)  # left x up, horizontal
    rel = joints - joints[:, :1]
    cols = []
    for name in ("left_ankle", "right_ankle", "left_wrist", "right_wrist"):
        v = rel[:, J[name]]
        cols += [v[:, 2], (v[:, :2] * forward).sum(-1)]
    for name in ("left_wrist", "right_wrist"):
        cols.append((rel[:, J[name], :2] * left).sum(-1))
    cols.append(joints[:, 0, 2])
    speed = np.linalg.norm(np.gradient(joints[:, 0, :2], axis=0), axis=-1) * fps
    feats = np.stack(cols + [speed], -1)
    feats = feats - feats.mean(0)
    return feats / np.maximum(feats.std(0), 0.02)[None]


def can_align(n_source: int, n_target: int) -> bool:
    """Whether an anchored path exists with at most MAX_STEP target frames per source frame."""
    return n_source >= 2 and n_target >= 1 and n_target - 1 <= MAX_STEP * (n_source - 1)


def align_pairs(sources: list[np.ndarray], targets: list[np.ndarray]) -> list[np.ndarray]:
    """Fractional target frame (Ls,) for every source frame, one array per (source, target) pair.

    Inputs are per-clip feature arrays (T, F) from ``alignment_features``; every pair must
    satisfy ``can_align``. Pairs of similar size are solved together in padded batches.
    """
    order = sorted(range(len(sources)), key=lambda p: (len(sources[p]), len(targets[p])))
    out: list[np.ndarray | None] = [None] * len(sources)
    start = 0
    while start < len(order):
        stop = start + 1
        while stop < len(order):
            cells = (stop - start + 1) * len(sources[order[stop]]) * max(len(targets[p]) for p in order[start:stop + 1])
            if cells > _CELL_BUDGET:
                break
            stop += 1
        batch = order[start:stop]
        for p, path in zip(batch, _dtw_batch([sources[p] for p in batch], [targets[p] for p in batch])):
            out[p] = path
        start = stop
    return out


def _dtw_batch(sources: list[np.ndarray], targets: list[np.ndarray]) -> list[np.ndarray]:
    n_pairs = len(sources)
    ls = np.array([len(s) for s in sources])
    lt = np.array([len(t) for t in targets])
    max_s, max_t, n_feat = ls.max(), lt.max(), sources[0].shape[1]
    src = np.zeros((n_pairs, max_s, n_feat), np.float32)
    tgt = np.zeros((n_pairs, max_t, n_feat), np.float32)
    for p in range(n_pairs):
        src[p, : ls[p]] = sources[p]
        tgt[p, : lt[p]] = targets[p]
    cost = ((src ** 2).sum(-1)[:, :, None] + (tgt ** 2).sum(-1)[:, None, :]
            - 2 * np.einsum("psf,ptf->pst", src, tgt))                      # (P, Ls, Lt) squared distances
    cost = np.where(np.arange(max_t)[None, None, :] >= lt[:, None, None], np.inf, cost).astype(np.float32)

    acc = np.full((n_pairs, max_t), np.inf, np.float32)
    acc[:, 0] = cost[:, 0, 0]
    back = np.zeros((n_pairs, max_s, max_t), np.int8)                      # step taken into (i, j)
    for i in range(1, max_s):
        options = np.full((MAX_STEP + 1, n_pairs, max_t), np.inf, np.float32)
        for step in range(MAX_STEP + 1):
            options[step, :, step:] = acc[:, : max_t - step]
        best = options.argmin(0)
        back[:, i] = best
        acc = np.take_along_axis(options, best[None], 0)[0] + cost[:, i]

    paths = []
    kernel = np.ones(_SMOOTHING) / _SMOOTHING
    for p in range(n_pairs):
        j = lt[p] - 1
        path = np.empty(ls[p], np.float64)
        for i in range(ls[p] - 1, -1, -1):
            path[i] = j
            j -= back[p, i, j]
        padded = np.pad(path, _SMOOTHING // 2, mode="edge")
        paths.append(np.convolve(padded, kernel, mode="valid").astype(np.float32))
    return paths
