"""The 28 keypoints ReFit edits: SMPL-X joints 0-21, the two eyes, index1 and ring1 of each hand.

This is data, not code: names, the parent tree of the 22 body joints, the left/right mirror
permutation and the named body-part groups that masks, instructions and the UI share.
Order and indices follow the paper (appendix B.1) so keypoints[i] means the same everywhere.
"""

from __future__ import annotations

import numpy as np

#: Keypoint names in model order. Index 22..27 are SMPL-X joints 23, 24, 25, 34, 40, 49.
KEYPOINT_NAMES: tuple[str, ...] = (
    "pelvis",          # 0
    "left_hip",        # 1
    "right_hip",       # 2
    "spine1",          # 3
    "left_knee",       # 4
    "right_knee",      # 5
    "spine2",          # 6
    "left_ankle",      # 7
    "right_ankle",     # 8
    "spine3",          # 9
    "left_foot",       # 10  (ball of the foot / toe base)
    "right_foot",      # 11
    "neck",            # 12
    "left_collar",     # 13
    "right_collar",    # 14
    "head",            # 15
    "left_shoulder",   # 16
    "right_shoulder",  # 17
    "left_elbow",      # 18
    "right_elbow",     # 19
    "left_wrist",      # 20
    "right_wrist",     # 21
    "left_eye",        # 22  SMPL-X 23 left_eye_smplhf
    "right_eye",       # 23  SMPL-X 24 right_eye_smplhf
    "left_index1",     # 24  SMPL-X 25
    "left_ring1",      # 25  SMPL-X 34
    "right_index1",    # 26  SMPL-X 40
    "right_ring1",     # 27  SMPL-X 49
)
NUM_KEYPOINTS = len(KEYPOINT_NAMES)  # 28
NUM_BODY_JOINTS = 22
KEYPOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

#: SMPL-X joint index of each keypoint (the paper's numbering).
SMPLX_INDEX: tuple[int, ...] = tuple(range(22)) + (23, 24, 25, 34, 40, 49)

#: Parent of each of the 22 body joints (SMPL-X kinematic tree); -1 for the root.
BODY_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19,
)

#: Keypoints rigid in one body joint's frame (the paper's data has zero hand/face pose),
#: keyed by keypoint index -> the body joint that carries it.
RIGID_EXTRAS: dict[int, int] = {22: 15, 23: 15, 24: 20, 25: 20, 26: 21, 27: 21}

#: Parent of all 28 keypoints: body tree plus each extra hanging off its carrier joint.
KEYPOINT_PARENTS: tuple[int, ...] = BODY_PARENTS + tuple(RIGID_EXTRAS[i] for i in range(22, 28))


def _mirror_permutation() -> np.ndarray:
    swap = {"left_": "right_", "right_": "left_"}
    perm = []
    for name in KEYPOINT_NAMES:
        for a, b in swap.items():
            if name.startswith(a):
                name = b + name[len(a):]
                break
        perm.append(KEYPOINT_INDEX[name])
    return np.asarray(perm, dtype=np.int64)


#: MIRROR_PERMUTATION[i] is the index of keypoint i's left/right counterpart (itself on the midline).
MIRROR_PERMUTATION: np.ndarray = _mirror_permutation()


def _group(*names: str) -> tuple[int, ...]:
    return tuple(sorted(KEYPOINT_INDEX[n] for n in names))


_LEFT_ARM = ("left_collar", "left_shoulder", "left_elbow", "left_wrist", "left_index1", "left_ring1")
_RIGHT_ARM = tuple(n.replace("left_", "right_") for n in _LEFT_ARM)
_LEFT_LEG = ("left_hip", "left_knee", "left_ankle", "left_foot")
_RIGHT_LEG = tuple(n.replace("left_", "right_") for n in _LEFT_LEG)
_TORSO_HEAD = ("spine1", "spine2", "spine3", "neck", "head", "left_eye", "right_eye")

#: Named body-part groups (keypoint indices). The pelvis belongs to the lower body: it carries
#: the root trajectory, which an upper-body edit must not move.
#:   upper_body: torso+head and both arms (spine1 up, collars, eyes, fingers)
#:   lower_body: pelvis and both legs
#:   left_arm / right_arm: collar, shoulder, elbow, wrist, index1, ring1 of that side
#:   both_arms: the two arms
#:   left_leg / right_leg: hip, knee, ankle, foot of that side
#:   torso_head: spine1-3, neck, head, eyes
BODY_PARTS: dict[str, tuple[int, ...]] = {
    "upper_body": _group(*_TORSO_HEAD, *_LEFT_ARM, *_RIGHT_ARM),
    "lower_body": _group("pelvis", *_LEFT_LEG, *_RIGHT_LEG),
    "left_arm": _group(*_LEFT_ARM),
    "right_arm": _group(*_RIGHT_ARM),
    "both_arms": _group(*_LEFT_ARM, *_RIGHT_ARM),
    "left_leg": _group(*_LEFT_LEG),
    "right_leg": _group(*_RIGHT_LEG),
    "torso_head": _group(*_TORSO_HEAD),
}

#: Mirror of each group name.
MIRROR_PART: dict[str, str] = {
    "left_arm": "right_arm", "right_arm": "left_arm",
    "left_leg": "right_leg", "right_leg": "left_leg",
}


def part_mask(part: str) -> np.ndarray:
    """(28,) float mask, 1 on the joints of a named body part."""
    if part not in BODY_PARTS:
        raise ValueError(f"unknown body part {part!r}; known: {', '.join(BODY_PARTS)}")
    mask = np.zeros(NUM_KEYPOINTS, dtype=np.float32)
    mask[list(BODY_PARTS[part])] = 1.0
    return mask


def mirror_keypoints(joints: np.ndarray, axis: int = 0) -> np.ndarray:
    """Left/right mirror of (..., 28, 3) keypoints: negate one horizontal axis and swap sides.

    ``axis`` is the lateral coordinate: 0 (x) both in Blender world and in model space.
    """
    out = joints[..., MIRROR_PERMUTATION, :].copy()
    out[..., axis] *= -1.0
    return out
