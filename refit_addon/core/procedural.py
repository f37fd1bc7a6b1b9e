"""A procedural walk on the ReFit body: the demo's source motion and a test fixture.

A parametric gait, not mocap: hip flexion a sinusoid, knee flexion peaking in swing, the
ankle keeping the foot roughly level, arms hanging and swinging against the legs, pelvis
yaw once per stride. The pelvis advances by the stance foot's backward
motion, so the planted foot does not slide. Blender world: the character walks towards -Y.
"""

from __future__ import annotations

import numpy as np

from .rotations import axis_angle_to_matrix
from .skeleton import REFIT_BONE_NAMES, forward_kinematics, refit_body


def _rot(axis: str, angle: np.ndarray) -> np.ndarray:
    aa = np.zeros(np.shape(angle) + (3,))
    aa[..., "XYZ".index(axis)] = angle
    return axis_angle_to_matrix(aa)


def walk(n_frames: int, fps: float = 30.0, *, cadence_hz: float = 0.9, hip_swing_deg: float = 25.0,
         arm_swing_deg: float = 18.0) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (T, 22, 3, 3) and pelvis positions (T, 3) of a straight walk."""
    skel = refit_body()
    t = np.arange(n_frames) / fps
    phase = 2 * np.pi * cadence_hz * t
    local = np.tile(np.eye(3), (n_frames, len(skel), 1, 1))
    j = {n: i for i, n in enumerate(REFIT_BONE_NAMES)}
    hip_amp = np.radians(hip_swing_deg)
    for side, sign, offset in (("L", 1.0, 0.0), ("R", -1.0, np.pi)):
        ph = phase + offset
        hip = -hip_amp * np.sin(ph)                                    # about X: negative = forward
        knee = np.radians(5) + np.radians(65) * ((1 + np.cos(ph - 0.4)) / 2) ** 2  # peaks in swing
        ankle = -0.6 * (hip + knee) + np.radians(8) * np.sin(ph)
        local[:, j[f"{side}_Hip"]] = _rot("X", hip)
        local[:, j[f"{side}_Knee"]] = _rot("X", knee)
        local[:, j[f"{side}_Ankle"]] = _rot("X", ankle)
        # Arms: hang at 78 degrees from the T-pose, swing against the same-side leg, elbow bent.
        swing = np.radians(arm_swing_deg) * np.sin(ph)
        local[:, j[f"{side}_Shoulder"]] = _rot("X", swing) @ _rot("Y", np.full(n_frames, sign * np.radians(78)))
        local[:, j[f"{side}_Elbow"]] = _rot("Z", np.full(n_frames, -sign * np.radians(15)) - sign * 0.5 * np.clip(-swing, 0, None))
    yaw = np.radians(4) * np.sin(phase)
    local[:, j["Pelvis"]] = _rot("Z", yaw) @ _rot("X", np.full(n_frames, np.radians(-3)))
    local[:, j["Spine2"]] = _rot("Z", -0.8 * yaw)
    local[:, j["Neck"]] = _rot("Z", -0.2 * yaw)

    # The pelvis advances by what the stance foot moves back, so that foot stays planted. A leg is in stance while its hip extends (the left one when cos(phase) < 0).
    root = np.zeros((n_frames, 3))
    _, pos = forward_kinematics(skel, local, root)
    feet = pos[:, [j["L_Foot"], j["R_Foot"]]]                          # (T, 2, 3), pelvis at 0
    stance = (np.cos(phase) >= 0).astype(int)
    root[1:, 1] = -np.cumsum(np.diff(feet[..., 1], axis=0)[np.arange(n_frames - 1), stance[1:]])
    # Height: the lower foot on the ground (at the ReFit body's rest foot height).
    root[:, 2] = skel.rest_pose()[1][j["L_Foot"], 2] - feet[..., 2].min(axis=1)
    return local, root


def walk_keypoints(n_frames: int, fps: float = 30.0, **gait) -> np.ndarray:
    """(T, 28, 3) keypoints of `walk` in Blender world."""
    from .rigmaps import refit_keypoint_rig

    local, root = walk(n_frames, fps, **gait)
    skel = refit_body()
    g, p = forward_kinematics(skel, local, root)
    return refit_keypoint_rig().keypoints_from_world(g, p, skel.names)
