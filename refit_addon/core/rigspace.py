"""Rig-space measures: what an animator sees on their own bones, beside the keypoint error.

Keypoints say nothing about a bone's twist about its own axis, or the direction of a bone
whose tail is no keypoint (toes, head top, hands). These measures look at the bones:

- ``basis_rotations``: each bone's local rotation (Blender's pose basis) from posed and rest
  matrices, the formula ``pose_b = pose_parent @ inv(rest_parent) @ rest_b @ basis_b``;
- ``angle_deg``: the angle between two rotations, per bone and frame (kept parts: the result
  against the source);
- ``twist_deg``: the part of a change that turns a bone about its own axis;
- ``flips``: frame steps of a bone beyond the source's largest step there plus 45 degrees;
- ``foot_sliding``: the share of frames a planted foot or toe bone slides.

Plain numpy, no bpy: the add-on feeds it sampled Blender armatures, the scripts BVH skeletons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: A frame step this much beyond the source's largest one on that bone counts as a flip.
FLIP_MARGIN_DEG = 45.0
#: Foot sliding: contact is a foot put down within CONTACT_M of the clip's ground in both
#: frames of a step, sliding is a contact step faster than SLIDE_MS horizontally, at
#: SLIDING_FPS (the common foot-skating measure, with the clip's own ground instead of Z = 0,
#: and a low swing not taken for a contact: ``foot_sliding``).
CONTACT_M = 0.05
SLIDE_MS = 0.5
SLIDING_FPS = 20.0


def basis_rotations(pose: np.ndarray, rest: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(T, B, 3, 3) local basis rotations from posed (T, B, 4, 4) and rest (B, 4, 4) bone
    matrices in one space (armature or world), scale removed."""
    rot = _unit_columns(pose[..., :3, :3])
    rest_rot = _unit_columns(rest[..., :3, :3])
    parent_rot = np.where((parents < 0)[:, None, None], np.eye(3), rot[:, parents.clip(min=0)])
    parent_rest = np.where((parents < 0)[:, None, None], np.eye(3), rest_rot[parents.clip(min=0)])
    frame = parent_rot @ np.swapaxes(parent_rest, -1, -2) @ rest_rot          # (T, B, 3, 3)
    return np.swapaxes(frame, -1, -2) @ rot


def local_deltas(parents: np.ndarray, deltas: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) each joint's world delta relative to its parent's (the root's as it is):
    a fit tree's local rotations, what the parent-relative measures and fades work on."""
    up = np.asarray(parents).clip(min=0)
    return np.where((np.asarray(parents) < 0)[:, None, None], deltas, np.swapaxes(deltas[:, up], -1, -2) @ deltas)


def world_deltas(parents: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(T, J, 3, 3) world deltas from local ones, down the fit tree: ``local_deltas`` undone."""
    out = np.empty_like(np.asarray(local, np.float64))
    for j, p in enumerate(parents):
        out[:, j] = local[:, j] if p < 0 else out[:, p] @ local[:, j]
    return out


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...) angle in degrees between rotations a and b (..., 3, 3)."""
    trace = np.einsum("...ij,...ij->...", a, b)      # trace(a^T b)
    return np.degrees(np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0)))


def twist_deg(relative: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """(...) |angle| in degrees of the twist of ``relative`` (..., 3, 3) about unit ``axis`` (..., 3)."""
    from .rotations import matrix_to_quaternion

    q = matrix_to_quaternion(relative)                                    # (..., 4) w, x, y, z
    along = np.abs(np.einsum("...i,...i->...", q[..., 1:], axis))
    return np.degrees(2 * np.arctan2(along, np.abs(q[..., 0])))


def step_deg(local: np.ndarray) -> np.ndarray:
    """(T-1, B) angle each bone's local rotation turns between consecutive frames."""
    return angle_deg(local[1:], local[:-1])


def flips(source: np.ndarray, result: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(B,) frame steps on ``frames`` (bool (T,); a step counts where either of its frames is in)
    where a bone turns more than the source's largest step there plus FLIP_MARGIN_DEG."""
    steps = np.asarray(frames, bool)
    steps = steps[1:] | steps[:-1]
    if not steps.any():
        return np.zeros(source.shape[1], dtype=int)
    src, new = step_deg(source)[steps], step_deg(result)[steps]
    return (new > src.max(axis=0) + FLIP_MARGIN_DEG).sum(axis=0)


def foot_sliding(feet: np.ndarray, fps: float, ground: float, within: np.ndarray | None = None) -> float:
    """Share of frame steps (at SLIDING_FPS) in which a foot point (T, F, 3), world Z up, metres,
    is put down (within CONTACT_M of ``ground``, ``feet.put_down``) and slides faster than
    SLIDE_MS. A foot swinging low at walking speed is not put down: real walks of every
    style read near zero (model card). ``within`` (T,) bool counts only the steps between two
    such frames (an edit's range), with contact read on the whole motion: a swing that began
    before the range is still a swing, not a foot sliding in its first frames."""
    from .canonical import resample
    from .feet import horizontal_speed, put_down

    feet = resample(np.asarray(feet, np.float64), fps, SLIDING_FPS)
    if len(feet) < 2:
        return 0.0
    speed = horizontal_speed(feet, SLIDING_FPS)
    down = np.stack([put_down(feet[:, f, 2] - ground, speed[:, f], SLIDING_FPS, CONTACT_M)
                     for f in range(feet.shape[1])], axis=1)
    contact = down[1:] & down[:-1]
    step = np.linalg.norm(np.diff(feet[..., :2], axis=0), axis=-1) * SLIDING_FPS
    sliding = (contact & (step > SLIDE_MS)).any(axis=1)
    if within is None:
        return float(sliding.mean())
    inside = resample(np.asarray(within, np.float64), fps, SLIDING_FPS) > 1.0 - 1e-9   # both neighbours inside
    counted = inside[1:] & inside[:-1]
    return float(sliding[counted].mean()) if counted.any() else 0.0


@dataclass
class RigSpaceReport:
    """Rig-space measures of one edit, over its edited frames."""

    kept_max_deg: float       # largest angle of a kept bone to the source (kept parts)
    kept_mean_deg: float
    twist_max_deg: float      # largest twist change about its own axis of an edited (not kept) bone
    twist_mean_deg: float
    flips: int                # bone frame steps beyond the source's largest there + 45 degrees
    sliding_source: float     # foot sliding share, source and result, rig foot and toe bones
    sliding_result: float

    def row(self) -> str:
        return (f"kept {self.kept_max_deg:6.2f} max / {self.kept_mean_deg:5.2f} mean deg, twist "
                f"{self.twist_max_deg:6.1f} max / {self.twist_mean_deg:5.2f} mean deg, flips {self.flips}, "
                f"sliding {100 * self.sliding_source:4.1f} -> {100 * self.sliding_result:4.1f}%")


def rig_space_report(source_local: np.ndarray, result_local: np.ndarray, axes: np.ndarray, kept: np.ndarray,
                     edited: np.ndarray, source_feet: np.ndarray, result_feet: np.ndarray,
                     fps: float) -> RigSpaceReport:
    """Measures over the ``edited`` frames (T,) of bones' local rotations (T, B, 3, 3).

    ``axes`` (B, 3): each bone's own axis in its local frame (Blender: +Y); ``kept`` (T, B)
    bool marks bones of parts the instruction does not name; feet (T, F, 3) are the world
    heads of the foot and toe bones."""
    edited = np.asarray(edited, bool)
    kept = np.asarray(kept, bool) & edited[:, None]
    free = ~np.asarray(kept, bool) & edited[:, None]
    angle = angle_deg(source_local, result_local)
    rel = np.swapaxes(source_local, -1, -2) @ result_local
    twist = twist_deg(rel, np.broadcast_to(axes, rel.shape[:-1]))
    ground = float(source_feet[..., 2].min())
    return RigSpaceReport(
        kept_max_deg=float(angle[kept].max()) if kept.any() else 0.0,
        kept_mean_deg=float(angle[kept].mean()) if kept.any() else 0.0,
        twist_max_deg=float(twist[free].max()) if free.any() else 0.0,
        twist_mean_deg=float(twist[free].mean()) if free.any() else 0.0,
        flips=int(flips(source_local, result_local, edited).sum()),
        sliding_source=foot_sliding(source_feet, fps, ground, edited),
        sliding_result=foot_sliding(result_feet, fps, ground, edited))


def keypoint_rig_report(rig, source_deltas: np.ndarray, result_deltas: np.ndarray, kept: np.ndarray,
                        edited: np.ndarray, source_keypoints: np.ndarray, result_keypoints: np.ndarray,
                        fps: float) -> RigSpaceReport:
    """``rig_space_report`` on a KeypointRig's fit joints (world deltas (T, J, 3, 3)): local
    rotations in the fit tree, each joint's axis toward its children (or its rigid keypoints)
    at rest, feet at the ankle and ball keypoints."""
    from . import keypoints as kp

    def local(deltas):
        return local_deltas(rig.parents, deltas)

    rest = rig.rest_keypoints()
    axes = np.tile([0.0, 0.0, 1.0], (rig.num_joints, 1))
    for j, name in enumerate(rig.joint_names):
        ends = [c for c in range(rig.num_joints) if rig.parents[c] == j]
        tips = [rig.rest_positions[c] for c in ends] + [rest[k] for k in np.flatnonzero(rig.carrier == j)]
        if tips:
            v = np.mean(tips, axis=0) - rig.rest_positions[j]
            if np.linalg.norm(v) > 1e-9:
                axes[j] = v / np.linalg.norm(v)      # deltas act on rest-world vectors
    feet = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
    return rig_space_report(local(source_deltas), local(result_deltas), axes, kept, edited,
                            source_keypoints[:, feet], result_keypoints[:, feet], fps)


def _unit_columns(m: np.ndarray) -> np.ndarray:
    return m / np.linalg.norm(m, axis=-2, keepdims=True).clip(1e-12)
