"""The ReFit body in batched torch: the few operations the triplet generators add to the core.

Training motion lives on the ReFit body as per-frame world deltas D (..., 22, 3, 3) and the
pelvis position (..., 3); keypoints come from the core's forward kinematics
(``KeypointRig.keypoints_from_deltas``). On top of that the generators need to:

- give every sample its own limb proportions without building a rig per sample,
- read clips at fractional frame times (DTW-aligned style targets, time warps),
- turn a joint's whole subtree about an axis through the joint (MotionCutMix, adjustments).
"""

from __future__ import annotations

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.rigmaps import refit_keypoint_rig
from ..core.rotations import (axis_angle_to_matrix, matrix_to_axis_angle, quaternion_to_matrix,
                              rotation_between)

REFIT = refit_keypoint_rig()
J = kp.KEYPOINT_INDEX
UP = torch.tensor([0.0, 0.0, 1.0])  # Blender world
#: Height of the ankle joint above the ground at rest: proportions rescale the leg above it.
ANKLE_REST_HEIGHT = float(REFIT.rest_positions[J["left_ankle"], 2])


def _subtree_table() -> np.ndarray:
    """(22, 22) bool: [j, k] when body joint k is j or one of its descendants."""
    table = np.eye(kp.NUM_BODY_JOINTS, dtype=bool)
    for k in range(1, kp.NUM_BODY_JOINTS):
        table[:, k] |= table[:, kp.BODY_PARENTS[k]]
    return table


SUBTREE = _subtree_table()


def keypoints(deltas: torch.Tensor, root: torch.Tensor, bone_scale: torch.Tensor | None = None) -> torch.Tensor:
    """(..., 28, 3) keypoints of the ReFit body, optionally with its bones resized.

    ``bone_scale`` (..., 22) must broadcast against ``deltas``' leading dimensions. Every bone
    hangs from its parent joint and is turned by that joint's delta, so multiplying the delta
    matrices by ``bone_scale[parent]`` scales exactly the bones leaving that joint (and the
    eye/finger offsets of head and wrists) while forward kinematics stays the core's own.
    """
    if bone_scale is not None:
        deltas = deltas * bone_scale[..., None, None].to(deltas.dtype)
    return REFIT.keypoints_from_deltas(deltas, root)


def random_bone_scales(rng: np.random.Generator, n: int, spread: float = 0.1) -> np.ndarray:
    """(n, 22) factors U(1 - spread, 1 + spread), equal for a joint and its mirror twin."""
    scale = rng.uniform(1.0 - spread, 1.0 + spread, (n, kp.NUM_BODY_JOINTS))
    twin = kp.MIRROR_PERMUTATION[: kp.NUM_BODY_JOINTS]
    return np.where(twin < np.arange(kp.NUM_BODY_JOINTS), scale[:, twin], scale)


_LEG_CHAIN = (J["pelvis"], J["left_hip"], J["left_knee"], J["left_ankle"])


def leg_ratio(bone_scale: np.ndarray) -> np.ndarray:
    """(...) pelvis-above-ankle height of a resized body over the ReFit body's, from (..., 22) scales."""
    rest = REFIT.rest_positions
    drops = [rest[a, 2] - rest[b, 2] for a, b in zip(_LEG_CHAIN[:-1], _LEG_CHAIN[1:])]
    scaled = sum(bone_scale[..., a] * d for a, d in zip(_LEG_CHAIN[:-1], drops))
    return scaled / sum(drops)


def rescale_root(root: torch.Tensor, ratio: torch.Tensor) -> torch.Tensor:
    """Pelvis path (..., T, 3) for legs ``ratio`` (...) times as long: strides and height scale
    with the legs (about the rest ankle height), so feet neither skate nor sink."""
    r = ratio[..., None, None].to(root.dtype)
    ground = torch.tensor([0.0, 0.0, ANKLE_REST_HEIGHT], dtype=root.dtype)
    return (root - ground) * r + ground


class FrameTable:
    """All cached frames in memory, read at integer or fractional rows.

    Integer rows (most reads) gather precomputed matrices; fractional rows blend the two
    neighbouring quaternions by normalized lerp, which between frames 0.1 s apart is slerp
    to well under a degree.
    """

    def __init__(self, quats: np.ndarray, roots: np.ndarray):
        self.quats = torch.from_numpy(np.asarray(quats, np.float32))       # (N, 22, 4)
        self.matrices = quaternion_to_matrix(self.quats)                   # (N, 22, 3, 3)
        self.roots = torch.from_numpy(np.asarray(roots, np.float32))       # (N, 3)

    def __call__(self, rows: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """World deltas (..., 22, 3, 3) and pelvis (..., 3) at ``rows`` (...) of the table."""
        rows = np.asarray(rows, np.float64)
        i0 = np.clip(np.floor(rows).astype(np.int64), 0, len(self.quats) - 1)
        if np.all(rows == i0):
            index = torch.from_numpy(i0)
            return self.matrices[index], self.roots[index]
        i1 = torch.from_numpy(np.minimum(i0 + 1, len(self.quats) - 1))
        w = torch.from_numpy((rows - i0).astype(np.float32))[..., None]
        i0 = torch.from_numpy(i0)
        q0, q1 = self.quats[i0], self.quats[i1]
        q1 = torch.where((q0 * q1).sum(-1, keepdim=True) < 0, -q1, q1)
        q = (1 - w[..., None]) * q0 + w[..., None] * q1
        return quaternion_to_matrix(q), (1 - w) * self.roots[i0] + w * self.roots[i1]


def turn_subtrees(deltas: torch.Tensor, joints, rotations: torch.Tensor) -> torch.Tensor:
    """Deltas with ``rotations[..., k, :, :]`` applied to ``joints[k]`` and all its descendants.

    Rotating a subtree's world deltas turns every point below the joint about the joint's
    position (which depends only on its ancestors), so bone lengths cannot change. The
    subtrees must be disjoint (both arms, both legs); all are turned in one product.
    """
    moved = np.concatenate([np.flatnonzero(SUBTREE[j]) for j in joints])
    owner = np.concatenate([np.full(SUBTREE[j].sum(), k) for k, j in enumerate(joints)])
    out = deltas.clone()
    out[..., moved, :, :] = rotations[..., owner, :, :] @ deltas[..., moved, :, :]
    return out


def turn_subtree(deltas: torch.Tensor, joint: int, rotation: torch.Tensor) -> torch.Tensor:
    """``turn_subtrees`` for one joint and one rotation (..., 3, 3)."""
    return turn_subtrees(deltas, (joint,), rotation[..., None, :, :])


def axis_rotation(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation by ``angle`` (...) radians about unit ``axis`` (..., 3), right-handed."""
    return axis_angle_to_matrix(axis * angle[..., None])


def rotation_taking(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) smallest rotation taking direction a onto b (the core's ``rotation_between``)."""
    return torch.from_numpy(rotation_between(a.double().numpy(), b.double().numpy())).to(a.dtype)


def blend_rotations(r0: torch.Tensor, r1: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Slerp of rotation matrices: r0 at weight 0, r1 at weight 1; ``weight`` (...) broadcasts."""
    step = matrix_to_axis_angle(r0.transpose(-1, -2) @ r1)
    return r0 @ axis_angle_to_matrix(step * weight[..., None].to(step.dtype))


def unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-9)
