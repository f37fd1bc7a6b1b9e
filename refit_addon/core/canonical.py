"""Model space: the frame, placement, scale and frame rate in which the network sees motion.

Model space is Y up (x, y, z)_model = (x, z, -y)_blender, so a Blender character facing -Y
faces +Z, its left still on +X. Each segment is canonicalized (first-frame pelvis at the
horizontal origin, initial facing +Z: appendix B.1) so the network never has to learn where
in the room or which way round a motion happens; segments produced one after another are
stitched back with a yaw + horizontal translation fitted by Kabsch on the pelvis and hips.
Coordinates are then scaled per axis into [-1, 1] with robust (central 95%) bounds, and
clips are resampled to the model's frame rate.

Yaw angles are rotations about +Y, right-handed: yaw theta takes +Z to (sin theta, 0, cos theta).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import keypoints as kp
from .rotations import axis_angle_to_matrix, slerp

_PELVIS = kp.KEYPOINT_INDEX["pelvis"]
#: The rigid-ish triangle used to stitch segments together (appendix B.2).
STITCH_JOINTS = (kp.KEYPOINT_INDEX["pelvis"], kp.KEYPOINT_INDEX["left_hip"], kp.KEYPOINT_INDEX["right_hip"])


def blender_to_model(x: np.ndarray) -> np.ndarray:
    """(..., 3) Blender world (Z up, facing -Y) -> model space (Y up, facing +Z)."""
    x = np.asarray(x)
    return np.stack([x[..., 0], x[..., 2], -x[..., 1]], axis=-1)


def model_to_blender(x: np.ndarray) -> np.ndarray:
    """(..., 3) model space -> Blender world; the inverse of ``blender_to_model``."""
    x = np.asarray(x)
    return np.stack([x[..., 0], -x[..., 2], x[..., 1]], axis=-1)


def yaw_matrix(yaw) -> np.ndarray:
    """(..., 3, 3) rotation by ``yaw`` radians about the model's +Y axis."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return axis_angle_to_matrix(yaw[..., None] * np.array([0.0, 1.0, 0.0]))


def facing_angle(joints_model: np.ndarray) -> np.ndarray:
    """(...) yaw of the body's forward direction, 0 when facing +Z, from (..., 28, 3) keypoints.

    Forward is across x up, where across (the body's left, +X at rest) averages the
    right-to-left vectors of the hips and the shoulders: two pairs are steadier than one.
    """
    j = np.asarray(joints_model, dtype=np.float64)
    across = (j[..., kp.KEYPOINT_INDEX["left_hip"], :] - j[..., kp.KEYPOINT_INDEX["right_hip"], :]
              + j[..., kp.KEYPOINT_INDEX["left_shoulder"], :] - j[..., kp.KEYPOINT_INDEX["right_shoulder"], :])
    forward = np.cross(across, [0.0, 1.0, 0.0])
    return np.arctan2(forward[..., 0], forward[..., 2])


@dataclass(frozen=True, eq=False)
class SegmentTransform:
    """A yaw about +Y then a horizontal translation: ``apply(x) = R_y(yaw) x + translation``."""

    yaw: float
    translation: np.ndarray  # (3,), y = 0

    def apply(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) points through the transform."""
        return np.asarray(x) @ yaw_matrix(self.yaw).T + self.translation

    def inverse(self, x: np.ndarray) -> np.ndarray:
        """(..., 3) points through the inverse transform (undoes ``apply``)."""
        return (np.asarray(x) - self.translation) @ yaw_matrix(self.yaw)


def canonicalize_segment(joints_model: np.ndarray) -> tuple[np.ndarray, SegmentTransform]:
    """(T, 28, 3) -> canonical copy and the transform that made it (``transform.inverse`` undoes it).

    Frame 0's pelvis goes to the horizontal origin (height kept) and its facing to +Z.
    """
    joints_model = np.asarray(joints_model, dtype=np.float64)
    yaw = -float(facing_angle(joints_model[0]))
    pelvis = joints_model[0, _PELVIS] * np.array([1.0, 0.0, 1.0])
    transform = SegmentTransform(yaw, -(yaw_matrix(yaw) @ pelvis))
    return transform.apply(joints_model), transform


def kabsch_yaw(src: np.ndarray, dst: np.ndarray) -> SegmentTransform:
    """Least-squares yaw + horizontal translation taking (N, 3) ``src`` onto ``dst``.

    Heights play no part (2D Kabsch on xz): stitching must not tilt the body or move it
    vertically. With centred points a, b the best yaw maximises sum b . R a, a closed form.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    a = src - src.mean(axis=0)
    b = dst - dst.mean(axis=0)
    # R_y(yaw) maps (x, z) to (x cos + z sin, -x sin + z cos).
    cos_term = (a[:, 0] * b[:, 0] + a[:, 2] * b[:, 2]).sum()
    sin_term = (a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]).sum()
    yaw = float(np.arctan2(sin_term, cos_term))
    translation = dst.mean(axis=0) - yaw_matrix(yaw) @ src.mean(axis=0)
    translation[1] = 0.0
    return SegmentTransform(yaw, translation)


def align_to(segment: np.ndarray, prev_points: np.ndarray, index=0) -> tuple[np.ndarray, SegmentTransform]:
    """Place ``segment`` (T, 28, 3) so its frame(s) ``index`` match the motion already produced.

    ``prev_points`` holds those frames as produced before: keypoints (..., 28, 3) or just the
    pelvis/left_hip/right_hip triangle (..., 3, 3), matching ``segment[index]`` in frames.
    The pelvis-hip triangle is nearly rigid, so its Kabsch yaw + translation carries the
    canonical segment back to where the previous one left the body.
    """
    segment = np.asarray(segment, dtype=np.float64)
    prev_points = np.asarray(prev_points, dtype=np.float64)
    if prev_points.shape[-2] == kp.NUM_KEYPOINTS:
        prev_points = prev_points[..., STITCH_JOINTS, :]
    transform = kabsch_yaw(segment[index][..., STITCH_JOINTS, :], prev_points)
    return transform.apply(segment), transform


@dataclass(frozen=True, eq=False)
class NormalizationStats:
    """Per-axis bounds (shared by all joints) mapped to [-1, 1]; saved with each checkpoint."""

    lo: np.ndarray  # (3,)
    hi: np.ndarray  # (3,)

    @classmethod
    def fit(cls, data: np.ndarray, coverage: float = 0.95) -> "NormalizationStats":
        """Bounds of the central ``coverage`` of (..., 3) data per axis, over all joints and frames.

        Percentiles (2.5, 97.5 by default) rather than min/max, so a few wild frames (mocap
        glitches, jumps) do not squeeze everything else into a small part of the range.
        """
        flat = np.asarray(data, dtype=np.float64).reshape(-1, 3)
        tail = 50.0 * (1.0 - coverage)
        lo, hi = np.percentile(flat, [tail, 100.0 - tail], axis=0)
        return cls(lo, hi)

    def _bounds_like(self, x):
        if isinstance(x, torch.Tensor):
            return (torch.as_tensor(self.lo, dtype=x.dtype, device=x.device),
                    torch.as_tensor(self.hi, dtype=x.dtype, device=x.device))
        return self.lo, self.hi

    def normalize(self, x):
        """(..., 3) numpy or torch -> [-1, 1] on the central range (outliers land outside)."""
        lo, hi = self._bounds_like(x)
        return 2.0 * (x - lo) / (hi - lo) - 1.0

    def denormalize(self, x):
        """Inverse of ``normalize``."""
        lo, hi = self._bounds_like(x)
        return (x + 1.0) * 0.5 * (hi - lo) + lo

    def to_dict(self) -> dict[str, list[float]]:
        return {"lo": [float(v) for v in self.lo], "hi": [float(v) for v in self.hi]}

    @classmethod
    def from_dict(cls, d: dict) -> "NormalizationStats":
        return cls(np.asarray(d["lo"], dtype=np.float64), np.asarray(d["hi"], dtype=np.float64))


def _resample_grid(n_frames: int, fps_in: float, fps_out: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source frame pairs and weights for output frames k at times k / fps_out.

    The output covers the same duration, never past the last input frame:
    n_out = floor((T - 1) * fps_out / fps_in + 1e-6) + 1 (the 1e-6 absorbs rounding, so
    31 frames at 30 fps give exactly 11 at 10 fps).
    """
    n_out = int(np.floor((n_frames - 1) * fps_out / fps_in + 1e-6)) + 1
    t = np.minimum(np.arange(n_out) * (fps_in / fps_out), n_frames - 1)
    i0 = np.floor(t).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_frames - 1)
    return i0, i1, t - i0


def resample(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """(T, ...) positions (or any per-frame values) linearly interpolated to ``fps_out``."""
    x = np.asarray(x, dtype=np.float64)
    i0, i1, w = _resample_grid(x.shape[0], fps_in, fps_out)
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i0] + w * x[i1]


def resample_quaternions(q: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """(T, ..., 4) quaternions (w, x, y, z) resampled to ``fps_out`` by slerp (shortest arc)."""
    q = np.asarray(q, dtype=np.float64)
    i0, i1, w = _resample_grid(q.shape[0], fps_in, fps_out)
    weights = np.broadcast_to(w.reshape((-1,) + (1,) * (q.ndim - 2)), (len(w),) + q.shape[1:-1])
    return slerp(q[i0], q[i1], weights)
