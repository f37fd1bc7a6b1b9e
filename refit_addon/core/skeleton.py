"""Kinematic skeletons: a rig's joint tree with rest pose, and forward kinematics.

A joint's world transform is ``G_j = G_parent @ [rest_rotation_j | offset_j] @ [R_j | 0]``:
the rest transform is relative to the parent, the pose rotation R_j acts in the joint's own
rest frame. That is how BVH channels (rest rotation = identity) and Blender pose bones
(rest = bone.matrix_local relative to the parent's) both read, so one code path serves both.

Pose fitting works with *world deltas* instead: ``D_j = G_j @ G_rest_j^T``, the world-frame
rotation of a joint away from its rest orientation. Positions then follow from the rest
bone vectors alone (``p_j = p_parent + D_parent @ (rest_j - rest_parent)``), independent of
how a rig orients its bone axes, which is what lets one initializer serve every rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from . import keypoints as kp


@dataclass(frozen=True)
class Skeleton:
    """Joint names, parents (parents[j] < j, root first), rest offsets and rest rotations."""

    names: tuple[str, ...]
    parents: np.ndarray          # (J,) int, -1 for the root
    offsets: np.ndarray          # (J, 3) rest translation in the parent's frame (metres)
    rest_rotations: np.ndarray = field(default=None)  # (J, 3, 3) rest rotation relative to the parent

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=np.int64)
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, len(parents))):
            raise ValueError("skeleton joints must be ordered root first with parents[j] < j")
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=np.float64))
        rest = self.rest_rotations
        rest = np.tile(np.eye(3), (len(parents), 1, 1)) if rest is None else np.asarray(rest, dtype=np.float64)
        object.__setattr__(self, "rest_rotations", rest)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def rest_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """World rest rotations (J, 3, 3) and positions (J, 3) with the root at its offset."""
        eye = np.tile(np.eye(3), (len(self), 1, 1))
        return forward_kinematics(self, eye, self.offsets[0])

    def reduced(self, keep: list[int]) -> "Skeleton":
        """The skeleton of the ``keep`` joints alone, each hung from its nearest kept ancestor.

        Dropped joints are frozen at rest; world rest transforms of the kept ones are unchanged.
        """
        keep = sorted(keep)
        rot, pos = self.rest_pose()
        new_index = {old: new for new, old in enumerate(keep)}
        parents, offsets, rests = [], [], []
        for old in keep:
            p = self.parents[old]
            while p != -1 and p not in new_index:
                p = self.parents[p]
            if p == -1:
                if parents:
                    raise ValueError(f"joint {self.names[old]!r} has no kept ancestor; keep the root of the chain")
                parents.append(-1)
                offsets.append(pos[old])
                rests.append(rot[old])
            else:
                parents.append(new_index[p])
                offsets.append(rot[p].T @ (pos[old] - pos[p]))
                rests.append(rot[p].T @ rot[old])
        return Skeleton(tuple(self.names[k] for k in keep), np.array(parents), np.array(offsets), np.array(rests))


def forward_kinematics(skeleton: Skeleton, local_rotations, root_position, local_translations=None):
    """World rotations (..., J, 3, 3) and positions (..., J, 3) from local pose rotations.

    ``local_rotations`` (..., J, 3, 3) and ``root_position`` (..., 3) may be numpy (computed in
    numpy, fast for long clips) or torch (differentiable); the result has the same type.
    ``local_translations`` (..., J, 3), when given, replaces the rest offsets frame by frame
    (BVH position channels); the root's position is always ``root_position``.
    """
    lib = np if isinstance(local_rotations, np.ndarray) else torch
    r = local_rotations
    if lib is np:
        rest, off = skeleton.rest_rotations, skeleton.offsets
        root = np.asarray(root_position, dtype=np.float64)
    else:
        rest = torch.as_tensor(skeleton.rest_rotations, dtype=r.dtype, device=r.device)
        off = torch.as_tensor(skeleton.offsets, dtype=r.dtype, device=r.device)
        root = root_position.to(r.dtype)
    batch = r.shape[:-3]
    rots, poss = [], []
    for j, p in enumerate(skeleton.parents):
        local = rest[j] @ r[..., j, :, :]
        if p < 0:
            rots.append(local)
            poss.append(lib.broadcast_to(root, batch + (3,)) if lib is np else root.expand(batch + (3,)))
            continue
        t = off[j] if local_translations is None else local_translations[..., j, :]
        rots.append(rots[p] @ local)
        poss.append(poss[p] + (rots[p] @ t[..., None])[..., 0])
    return lib.stack(rots, -3), lib.stack(poss, -2)


def local_rotations_from_world(skeleton: Skeleton, world_rotations):
    """Inverse of FK for rotations: (..., J, 3, 3) world -> local pose rotations (numpy or torch)."""
    is_np = isinstance(world_rotations, np.ndarray)
    g = torch.from_numpy(np.asarray(world_rotations, dtype=np.float64)) if is_np else world_rotations
    rest = torch.as_tensor(skeleton.rest_rotations, dtype=g.dtype, device=g.device)
    parents = torch.as_tensor(skeleton.parents.clip(min=0))
    g_parent = g[..., parents, :, :]
    eye = torch.eye(3, dtype=g.dtype, device=g.device)
    g_parent = torch.where(torch.as_tensor(skeleton.parents < 0)[:, None, None], eye, g_parent)
    local = rest.transpose(-1, -2) @ g_parent.transpose(-1, -2) @ g
    return local.numpy() if is_np else local


# ---------------------------------------------------------------------------------------------
# The ReFit body: SMPL-X topology, adult proportions (about 1.70 m to the top of the head).
# Blender world: Z up, metres, facing -Y, the character's left on +X, T-pose, feet on the ground.

REFIT_BONE_NAMES: tuple[str, ...] = (
    "Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle", "R_Ankle",
    "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head", "L_Shoulder",
    "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist",
)

# Left side and midline joints; the right side mirrors x. Our own numbers for a ~1.70 m adult.
_REFIT_JOINTS_LEFT = {
    "pelvis": (0.0, 0.0, 0.95),
    "left_hip": (0.085, 0.0, 0.87),
    "spine1": (0.0, 0.005, 1.06),
    "left_knee": (0.095, -0.005, 0.49),
    "spine2": (0.0, 0.01, 1.18),
    "left_ankle": (0.10, 0.025, 0.08),
    "spine3": (0.0, 0.005, 1.24),
    "left_foot": (0.115, -0.105, 0.025),
    "neck": (0.0, 0.015, 1.46),
    "left_collar": (0.07, 0.01, 1.39),
    "head": (0.0, 0.0, 1.545),
    "left_shoulder": (0.175, 0.015, 1.40),
    "left_elbow": (0.435, 0.02, 1.40),
    "left_wrist": (0.685, 0.015, 1.40),
    # Rigid extras in the head / wrist frame (T-pose, palms down).
    "left_eye": (0.032, -0.085, 1.61),
    "left_index1": (0.78, -0.02, 1.395),
    "left_ring1": (0.77, 0.025, 1.395),
}


def refit_rest_keypoints() -> np.ndarray:
    """(28, 3) rest positions of the ReFit body's keypoints in Blender world."""
    out = np.zeros((kp.NUM_KEYPOINTS, 3))
    for i, name in enumerate(kp.KEYPOINT_NAMES):
        left = name.replace("right_", "left_")
        x, y, z = _REFIT_JOINTS_LEFT[left]
        out[i] = (-x if name.startswith("right_") else x, y, z)
    return out


def refit_body() -> Skeleton:
    """The default ReFit body: the demo character's rig and the pose initializer's rig."""
    rest = refit_rest_keypoints()[: kp.NUM_BODY_JOINTS]
    parents = np.array(kp.BODY_PARENTS)
    offsets = rest.copy()
    offsets[1:] = rest[1:] - rest[parents[1:]]
    return Skeleton(REFIT_BONE_NAMES, parents, offsets)
