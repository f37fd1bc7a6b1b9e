"""A procedural walk on the ReFit body: the demo's source motion and a test fixture.

A parametric gait, not mocap, built from where the feet go: each foot stays planted for 60%
of the cycle and swings to its next footprint with a smooth lift; the pelvis moves forward at
a constant speed, bobbing up over each stance leg; hips and knees come from two-bone inverse
kinematics in the sagittal plane, the ankle keeps the foot level, the arms swing against the
legs. So planted feet never slide and the pelvis never moves back (an earlier angle-driven
gait slid its feet and stepped the pelvis back at up to 1.9 m/s, which no mocap does).
Blender world: the character walks towards -Y.
"""

from __future__ import annotations

import numpy as np

from .rotations import axis_angle_to_matrix
from .skeleton import REFIT_BONE_NAMES, forward_kinematics, refit_body

STANCE = 0.6          # share of the cycle a foot is on the ground
CLEARANCE = 0.06      # m the ankle lifts at mid-swing
REACH = 0.985         # the longest the leg gets, as a share of thigh + shin
BOB = 0.02            # m the pelvis rises and falls about its mean, twice per cycle


def _rot(axis: str, angle: np.ndarray) -> np.ndarray:
    aa = np.zeros(np.shape(angle) + (3,))
    aa[..., "XYZ".index(axis)] = angle
    return axis_angle_to_matrix(aa)


def _down_angle(v: np.ndarray) -> np.ndarray:
    """Angle of (..., 3) vectors from straight down in the Y-Z plane; + leans back (+Y)."""
    return np.arctan2(v[..., 1], -v[..., 2])


def _foot_path(u: np.ndarray, stride: float) -> tuple[np.ndarray, np.ndarray]:
    """Ankle position relative to the hip along Y (+ behind) and its lift, at cycle phase
    ``u`` in [0, 1) from heel strike: planted (moving back with the body), then swinging."""
    half = STANCE * stride / 2
    swing = np.clip((u - STANCE) / (1 - STANCE), 0, 1)
    travelled = swing - np.sin(2 * np.pi * swing) / (2 * np.pi)          # 0 -> 1, still at both ends
    rel = np.where(u < STANCE, -half + stride * u, half + stride * (u - STANCE) - stride * travelled)
    return rel, np.where(u < STANCE, 0.0, CLEARANCE * np.sin(np.pi * swing) ** 2)


def walk(n_frames: int, fps: float = 30.0, *, cadence_hz: float = 0.9, stride_m: float = 1.0,
         arm_swing_deg: float = 18.0) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, 22, 3, 3) and pelvis positions (T, 3) of a straight walk."""
    skel = refit_body()
    rest = skel.rest_pose()[1]
    j = {n: i for i, n in enumerate(REFIT_BONE_NAMES)}
    cycle = cadence_hz * np.arange(n_frames) / fps
    local = np.tile(np.eye(3), (n_frames, len(skel), 1, 1))
    thigh = rest[j["L_Knee"]] - rest[j["L_Hip"]]
    shin = rest[j["L_Ankle"]] - rest[j["L_Knee"]]
    l1, l2 = np.linalg.norm(thigh[1:]), np.linalg.norm(shin[1:])        # lengths in the Y-Z plane
    reach = REACH * (l1 + l2)
    legs = {}
    for side, offset in (("L", 0.0), ("R", 0.5)):
        u = np.mod(cycle + offset, 1.0)
        legs[side] = (u,) + _foot_path(u, stride_m)
    # Pelvis height: a smooth bob, highest over each mid-stance, placed as high as the planted
    # legs reach (the further the foot is behind or ahead, the lower the hip can be).
    highest = np.min([np.where(u < STANCE, np.sqrt(reach ** 2 - rel ** 2), np.inf)
                      for u, rel, _ in legs.values()], axis=0)
    bob = BOB * np.cos(4 * np.pi * (legs["L"][0] - STANCE / 2))
    hip_above_ankle = (highest - bob).min() + bob
    hip_z = rest[j["L_Ankle"], 2] + hip_above_ankle
    root = np.zeros((n_frames, 3))
    root[:, 1] = -stride_m * cycle
    root[:, 2] = hip_z + rest[j["Pelvis"], 2] - rest[j["L_Hip"], 2]
    for side in ("L", "R"):
        u, rel, lift = legs[side]
        target = np.stack([np.zeros(n_frames), rel, lift - hip_above_ankle], -1)   # ankle - hip
        d = np.minimum(np.linalg.norm(target[:, 1:], axis=-1), reach)
        bend = np.arccos(np.clip((d ** 2 - l1 ** 2 - l2 ** 2) / (2 * l1 * l2), -1, 1))   # shin vs thigh
        thigh_angle = _down_angle(target) - np.arctan2(l2 * np.sin(bend), l1 + l2 * np.cos(bend))
        hip = thigh_angle - _down_angle(thigh)
        knee = thigh_angle + bend - _down_angle(shin) - hip
        local[:, j[f"{side}_Hip"]] = _rot("X", hip)
        local[:, j[f"{side}_Knee"]] = _rot("X", knee)
        local[:, j[f"{side}_Ankle"]] = _rot("X", -(hip + knee))          # foot level
        # Arms: hang at 78 degrees from the T-pose, swing against the same-side leg (furthest
        # back at its heel strike), elbow bent a little more when the arm comes forward.
        sign = 1.0 if side == "L" else -1.0
        swing = np.radians(arm_swing_deg) * np.cos(2 * np.pi * u)
        local[:, j[f"{side}_Shoulder"]] = _rot("X", swing) @ _rot("Y", np.full(n_frames, sign * np.radians(78)))
        local[:, j[f"{side}_Elbow"]] = _rot("Z", np.full(n_frames, -sign * np.radians(15)) - sign * 0.5 * np.clip(-swing, 0, None))
    return local, root


def walk_keypoints(n_frames: int, fps: float = 30.0, **gait) -> np.ndarray:
    """(T, 28, 3) keypoints of `walk` in Blender world."""
    from .rigmaps import refit_keypoint_rig

    local, root = walk(n_frames, fps, **gait)
    skel = refit_body()
    g, p = forward_kinematics(skel, local, root)
    return refit_keypoint_rig().keypoints_from_world(g, p, skel.names)
