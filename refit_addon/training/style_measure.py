"""A style measure for walks: which Bandai Namco style a motion looks like.

Trained on the real takes of the train split only (dataset-2's seven walk styles, walks and
walking turns), so it can judge an edit of a held-out walk without having seen the edit's
source or any model output. Features are what tells styles apart and survives a turn: the
pose seen from the body's own heading, relative to the floor and scaled by body size (mean
and spread over a window), how fast each keypoint moves in that frame, and the pelvis's
speed and bob. A multinomial logistic regression reads them; a motion's style is the one
its windows vote for with the most log-probability.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.feet import ground_height
from ..core.posefit import heading_rotation
from ..core.rigmaps import body_size
from . import body
from .motion_cache import MotionCache

#: The styles of dataset-2, each performed for every walk: the measure's classes.
STYLES = ("normal", "active", "elderly", "exhausted", "feminine", "masculine", "youthful")
#: The contents the measure reads (all at 10 fps in the cache).
WALKS = ("walk", "walk-turn-left", "walk-turn-right")
WINDOW = 30                 # frames at 10 fps: 3 s, more than one stride of the slowest walk
HOP = 10
_K = kp.NUM_KEYPOINTS * 3
#: The parts of ``window_features``: posture, how far the limbs swing, how fast, and travel.
FEATURE_GROUPS = {"posture": slice(0, _K), "pose spread": slice(_K, 2 * _K), "limb speed": slice(2 * _K, 3 * _K),
                  "travel and bob": slice(3 * _K, 3 * _K + 3)}


def _local(joints: np.ndarray, size: float) -> np.ndarray:
    """(T, 28, 3) pelvis-centred, heading-free, floor-relative keypoints over ``size``."""
    turn = heading_rotation(torch.from_numpy(joints)).numpy()     # each frame turned to face -Y
    centred = joints - np.r_[0.0, 0.0, ground_height(joints)]
    centred[..., :2] -= joints[:, :1, :2]
    return np.einsum("tab,tkb->tka", turn, centred) / size


def window_features(joints: np.ndarray, fps: float = 10.0) -> np.ndarray:
    """(W, F) features of each WINDOW-frame window (hop HOP) of a (T, 28, 3) motion at 10 fps;
    one window over the whole motion when it is shorter."""
    if fps != 10.0:
        from ..core.canonical import resample

        joints = resample(joints, fps, 10.0)
    joints = np.asarray(joints, np.float64)
    size = body_size(dict(zip(kp.KEYPOINT_NAMES, joints[len(joints) // 2])))
    local, root = _local(joints, size), joints[:, 0] / size
    starts = range(0, max(len(joints) - WINDOW, 0) + 1, HOP)
    rows = []
    for a in starts:
        w, r = local[a:a + WINDOW], root[a:a + WINDOW]
        velocity = np.abs(np.diff(w, axis=0)).mean(0) * 10.0
        speed = np.linalg.norm(np.diff(r[:, :2], axis=0), axis=-1) * 10.0
        rows.append(np.concatenate([w.mean(0).ravel(), w.std(0).ravel(), velocity.ravel(),
                                    [speed.mean(), speed.std(), r[:, 2].std()]]))
    return np.asarray(rows)


@dataclass
class StyleMeasure:
    """Logistic regression over ``window_features``, standardized by the training windows."""

    mean: np.ndarray
    scale: np.ndarray
    weight: np.ndarray          # (F, classes)
    bias: np.ndarray            # (classes,)

    @classmethod
    def train(cls, cache: MotionCache, split: str = "train", l2: float = 1e-3, steps: int = 300) -> "StyleMeasure":
        x, y = [], []
        for clip, motion in walk_takes(cache, split):
            f = window_features(motion)
            x.append(f)
            y += [STYLES.index(clip.style)] * len(f)
        x = np.concatenate(x)
        mean, scale = x.mean(0), x.std(0) + 1e-6
        xt = torch.tensor((x - mean) / scale, dtype=torch.float64)
        yt = torch.tensor(y)
        w = torch.zeros(x.shape[1], len(STYLES), dtype=torch.float64, requires_grad=True)
        b = torch.zeros(len(STYLES), dtype=torch.float64, requires_grad=True)
        opt = torch.optim.LBFGS([w, b], max_iter=steps, line_search_fn="strong_wolfe")

        def loss():
            opt.zero_grad()
            value = torch.nn.functional.cross_entropy(xt @ w + b, yt) + l2 * w.square().sum()
            value.backward()
            return value

        opt.step(loss)
        return cls(mean, scale, w.detach().numpy(), b.detach().numpy())

    def log_probabilities(self, joints: np.ndarray, fps: float = 10.0) -> np.ndarray:
        """(classes,) the motion's summed log-probability per style over its windows."""
        z = (window_features(joints, fps) - self.mean) / self.scale @ self.weight + self.bias
        z = z - z.max(1, keepdims=True)
        return (z - np.log(np.exp(z).sum(1, keepdims=True))).sum(0)

    def style(self, joints: np.ndarray, fps: float = 10.0) -> str:
        return STYLES[int(np.argmax(self.log_probabilities(joints, fps)))]

    def evidence(self, joints: np.ndarray, style: str, fps: float = 10.0) -> dict[str, float]:
        """How much each FEATURE_GROUPS group says ``style`` rather than normal: its share of
        the logit difference, averaged over the windows. The difference of two motions' evidence
        says what one changed of the other in the measure's eyes (posture or dynamics)."""
        z = (window_features(joints, fps) - self.mean) / self.scale
        towards = self.weight[:, STYLES.index(style)] - self.weight[:, STYLES.index("normal")]
        return {name: float((z[:, part] @ towards[part]).mean()) for name, part in FEATURE_GROUPS.items()}


def walk_takes(cache: MotionCache, split: str):
    """(clip record, (T, 28, 3) keypoints at 10 fps) of the split's real walks in STYLES."""
    for i, clip in enumerate(cache.clips):
        if clip.split == split and clip.content in WALKS and clip.style in STYLES \
                and clip.name.startswith("dataset-2"):
            deltas, root = cache.clip_motion(i)
            yield clip, body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root)).numpy()
