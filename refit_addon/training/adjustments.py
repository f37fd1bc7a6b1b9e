"""Fine-grained adjustments: parametric edits of real motion whose targets are exact.

Each kind turns a joint's world delta, with everything below it, about an anatomical axis
(``body.turn_subtree``), or re-poses the legs with two-bone IK so the feet stay where they
were; forward kinematics then gives the keypoints, so bone lengths never change. The axis of
every kind is chosen so that one keypoint quantity changes by exactly the asked amount
(rotating about a plane's normal shifts in-plane angles by exactly the rotation angle), and
``measure`` computes that quantity from keypoints alone: evaluation applies it to a model's
output and compares the change source -> output (``change``) with what was asked.

Angles are in degrees, distances in metres, speed and swing as factors. Keypoints are in
Blender world (Z up); "left" and "forward" come from the hips, which no kind moves.
Edits take a time profile (T,) in [0, 1]: the share of the amount applied at each frame, so
an edit can cover a sub-range of frames with smooth ramps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core import keypoints as kp
from . import body
from .body import J, UP, axis_rotation, turn_subtree, turn_subtrees, unit

FPS = 10.0


@dataclass(frozen=True)
class Kind:
    """One adjustment: the amounts it is asked for, its sides and how its change is measured."""

    amounts: tuple[float, ...]   # signed options (factors for "x")
    sides: tuple[str, ...]       # "left" / "right" / "both", or "" when it has no side
    unit: str                    # "deg", "m" or "x"
    relative: bool               # change = target / source (else target - source)


KINDS: dict[str, Kind] = {
    "arm_raise": Kind((15.0, 30.0, 45.0, -15.0, -30.0), ("left", "right", "both"), "deg", False),
    "crouch": Kind((-0.05, -0.1, -0.2, 0.05, 0.1), ("",), "m", False),
    "lean": Kind((10.0, 20.0, 30.0, -10.0, -20.0), ("",), "deg", False),
    "head_turn": Kind((20.0, 40.0, 60.0, -20.0, -40.0, -60.0), ("",), "deg", False),
    "head_pitch": Kind((15.0, 30.0, -15.0, -30.0), ("",), "deg", False),
    "stance": Kind((0.1, 0.2, -0.05, -0.1), ("",), "m", False),
    "arm_swing": Kind((1.5, 2.0, 0.5, 0.25), ("left", "right", "both"), "x", True),
    "kick_height": Kind((15.0, 30.0), ("left", "right"), "deg", False),
    "speed": Kind((1.25, 1.5, 2.0, 0.75, 0.5), ("",), "x", True),
}

#: The body part each kind edits, for the sample's mask (None: the whole body moves).
_ARMS = {"left": "left_arm", "right": "right_arm", "both": "both_arms"}
_PART = {"arm_raise": _ARMS, "arm_swing": _ARMS, "kick_height": {"left": "left_leg", "right": "right_leg"},
         "lean": "upper_body", "head_turn": "torso_head", "head_pitch": "torso_head"}


def edit_mask(kind: str, side: str) -> np.ndarray:
    """(28,) the keypoints an adjustment may move."""
    part = _PART.get(kind)
    if part is None:
        return np.ones(kp.NUM_KEYPOINTS, np.float32)
    return kp.part_mask(part[side] if isinstance(part, dict) else part)


# ---------------------------------------------------------------------------------------------
# Measuring (keypoints only)


def body_axes(joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The body's left and forward directions (..., 3), horizontal, from the hips."""
    across = joints[..., J["left_hip"], :] - joints[..., J["right_hip"], :]
    left = unit(across * torch.tensor([1.0, 1.0, 0.0], dtype=joints.dtype))
    return left, torch.cross(left, UP.to(joints.dtype).expand_as(left), dim=-1)


def _dot(a, b):
    return (a * b).sum(-1)


def _deg(x):
    return torch.rad2deg(x)


def _arm_elevation(j, side):
    u = j[..., J[f"{side}_elbow"], :] - j[..., J[f"{side}_shoulder"], :]
    return _deg(torch.acos((-u[..., 2] / u.norm(dim=-1).clamp_min(1e-9)).clamp(-1, 1)))


def _sagittal(v, joints):
    """Angle of v in the body's forward/down plane: 0 pointing down, positive forward."""
    _, forward = body_axes(joints)
    return _deg(torch.atan2(_dot(v, forward), -v[..., 2]))


def _arm_sagittal(j, side):
    return _sagittal(j[..., J[f"{side}_elbow"], :] - j[..., J[f"{side}_shoulder"], :], j)


def _leg_sagittal(j, side):
    return _sagittal(j[..., J[f"{side}_ankle"], :] - j[..., J[f"{side}_hip"], :], j)


def _torso_pitch(j):
    v = j[..., J["neck"], :] - j[..., J["spine1"], :]
    _, forward = body_axes(j)
    return _deg(torch.atan2(_dot(v, forward), v[..., 2]))


def _head_yaw(j):
    flat = torch.tensor([1.0, 1.0, 0.0], dtype=j.dtype)
    eyes = (j[..., J["left_eye"], :] - j[..., J["right_eye"], :]) * flat
    shoulders = (j[..., J["left_shoulder"], :] - j[..., J["right_shoulder"], :]) * flat
    return _deg(torch.atan2(torch.cross(shoulders, eyes, dim=-1)[..., 2], _dot(shoulders, eyes)))


def _gaze_elevation(j):
    across = unit(j[..., J["left_eye"], :] - j[..., J["right_eye"], :])
    gaze = 0.5 * (j[..., J["left_eye"], :] + j[..., J["right_eye"], :]) - j[..., J["head"], :]
    up = unit(UP.to(j.dtype) - _dot(UP.to(j.dtype), across)[..., None] * across)
    ahead = torch.cross(across, up, dim=-1)
    return _deg(torch.atan2(_dot(gaze, up), _dot(gaze, ahead)))


def _stance_width(j):
    left, _ = body_axes(j)
    return _dot(j[..., J["left_ankle"], :] - j[..., J["right_ankle"], :], left)


def _sides(side: str) -> tuple[str, ...]:
    return ("left", "right") if side == "both" else (side,)


def series(kind: str, joints: torch.Tensor, side: str = "", fps: float = FPS) -> torch.Tensor:
    """(..., T) the per-frame quantity of ``kind`` (speed: (..., T - 1), between frames).

    For two sides the per-frame values of both are averaged.
    """
    if kind in ("arm_raise", "arm_swing", "kick_height"):
        fn = {"arm_raise": _arm_elevation, "arm_swing": _arm_sagittal, "kick_height": _leg_sagittal}[kind]
        return torch.stack([fn(joints, s) for s in _sides(side)]).mean(0)
    if kind == "crouch":
        return joints[..., 0, 2]
    if kind == "lean":
        return _torso_pitch(joints)
    if kind == "head_turn":
        return _head_yaw(joints)
    if kind == "head_pitch":
        return _gaze_elevation(joints)
    if kind == "stance":
        return _stance_width(joints)
    if kind == "speed":
        return (joints[..., 1:, :, :] - joints[..., :-1, :, :]).norm(dim=-1).mean(-1) * fps
    raise ValueError(f"unknown adjustment {kind!r}; known: {', '.join(KINDS)}")


def measure(kind: str, joints, side: str = "", frames: tuple[int, int] | None = None, fps: float = FPS) -> float:
    """The quantity an adjustment changes, from (T, 28, 3) Blender-world keypoints alone.

    arm_raise: mean upper-arm elevation from hanging (deg); crouch: mean pelvis height (m);
    lean: mean torso pitch, forward positive (deg); head_turn: mean head yaw against the
    shoulders, left positive (deg); head_pitch: mean gaze elevation (deg); stance: mean
    lateral ankle distance (m); arm_swing: std of the upper arm's forward angle (deg);
    kick_height: highest forward angle of the leg (deg); speed: mean keypoint speed (m/s).
    ``frames`` (begin, end) limits it to those frames; "both" sides average the two arms.
    """
    j = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    if frames is not None:
        j = j[frames[0]:frames[1]]
    if kind == "arm_swing":
        return float(torch.stack([series(kind, j, s).std() for s in _sides(side)]).mean())
    values = series(kind, j, side, fps)
    return float(values.max() if kind == "kick_height" else values.mean())


def change(kind: str, source, target, side: str = "", frames=None, fps: float = FPS) -> float:
    """How much ``target`` differs from ``source`` in ``kind``'s quantity: a ratio for arm swing
    and speed, a difference otherwise; this is what the instruction's amount asks for."""
    a, b = (measure(kind, x, side, frames, fps) for x in (source, target))
    return b / a if KINDS[kind].relative else b - a


# ---------------------------------------------------------------------------------------------
# Editing (world deltas, batched over samples)


def ramp_profile(n_frames: int, begin: int, end: int | None, ramp: int) -> np.ndarray:
    """(T,) 0 before ``begin``, smoothstep up over ``ramp`` frames, 1, and down to 0 at ``end``
    (None: no ramp down); the plateau is [begin + ramp, end - ramp)."""
    t = np.arange(n_frames, dtype=np.float64)
    up = np.clip((t - begin + 1) / (ramp + 1), 0, 1)
    down = np.ones(n_frames) if end is None else np.clip((end - t) / (ramp + 1), 0, 1)
    x = np.minimum(up, down)
    return x * x * (3 - 2 * x)


def _side_on(side: np.ndarray, which: str) -> torch.Tensor:
    return torch.from_numpy(np.isin(side, (which, "both")).astype(np.float32))


#: (2, 3) hip, knee, ankle of the left and the right leg; the legs' thigh and shin lengths.
_LEGS = np.array([[J[f"{s}_{n}"] for n in ("hip", "knee", "ankle")] for s in ("left", "right")])
_THIGH, _SHIN = (np.linalg.norm(np.diff(body.REFIT.rest_positions[_LEGS], axis=1), axis=-1)).T


def _place_ankles(deltas, root, targets, left, passes: int = 2):
    """Two-bone IK: turn knees then hips so the ankles reach ``targets`` (..., 2, 3), the feet
    keeping their world orientation. Unreachable targets are approached as far as the leg goes;
    a second pass corrects the knee angle where the first had to guess the bending plane."""
    l1, l2 = (torch.as_tensor(x, dtype=deltas.dtype) for x in (_THIGH, _SHIN))
    left = left[..., None, :]
    original = deltas
    for _ in range(passes):
        p = body.REFIT.positions_from_deltas(deltas, root)
        hip, knee, ankle = (p[..., _LEGS[:, i], :] for i in range(3))             # (..., 2, 3)
        thigh, shin, goal = knee - hip, ankle - knee, targets - hip
        reach = torch.minimum(torch.maximum(goal.norm(dim=-1), (l1 - l2).abs() + 1e-3), (l1 + l2) * 0.9999)
        interior_now = torch.acos((_dot(-thigh, shin) / (l1 * l2)).clamp(-1, 1))
        interior = torch.acos(((l1 ** 2 + l2 ** 2 - reach ** 2) / (2 * l1 * l2)).clamp(-1, 1))
        # Flexion axis: normal of the leg's plane; for a straight (or overstretched) knee, the
        # body's left made perpendicular to the thigh, which bends the knee forward.
        normal = torch.cross(thigh, shin, dim=-1)
        fallback = unit(left - _dot(left, unit(thigh))[..., None] * unit(thigh))
        bent = (normal.norm(dim=-1) > 0.05 * l1 * l2) & (_dot(normal, left) > 0)
        bend = axis_rotation(torch.where(bent[..., None], unit(normal), fallback), interior_now - interior)
        deltas = turn_subtrees(deltas, _LEGS[:, 1], bend)
        reached = thigh + (bend @ shin[..., None])[..., 0]
        deltas = turn_subtrees(deltas, _LEGS[:, 0], body.rotation_taking(reached, goal))
    feet = np.flatnonzero(body.SUBTREE[J["left_ankle"]] | body.SUBTREE[J["right_ankle"]])
    deltas = deltas.clone()
    deltas[..., feet, :, :] = original[..., feet, :, :]
    return deltas


def adjust(kind: str, deltas: torch.Tensor, root: torch.Tensor, joints: torch.Tensor, amount: np.ndarray,
           side: np.ndarray, profile: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Edited world deltas (n, T, 22, 3, 3) and pelvis (n, T, 3) of the ReFit body.

    ``joints`` are the keypoints of (deltas, root) (the caller has them from ``feasible``),
    ``amount`` (n,) in ``KINDS[kind]``'s unit, ``side`` (n,) strings, ``profile`` (n, T) the
    share of the amount at each frame. Speed is not an edit of poses: see ``warp_times``.
    """
    dtype = deltas.dtype
    left, _ = body_axes(joints)
    share = profile.to(dtype)
    a = torch.as_tensor(np.asarray(amount, np.float64), dtype=dtype)[:, None] * share   # (n, T)
    radians = torch.deg2rad(a)
    on = torch.stack([_side_on(side, s) for s in ("left", "right")], -1)[:, None]      # (n, 1, 2)
    if kind == "arm_raise":  # about the normal of the arm's vertical plane: elevation shifts exactly
        shoulders, elbows = [J["left_shoulder"], J["right_shoulder"]], [J["left_elbow"], J["right_elbow"]]
        u = joints[..., elbows, :] - joints[..., shoulders, :]
        elevation = torch.deg2rad(torch.stack([_arm_elevation(joints, s) for s in ("left", "right")], -1))
        # The axis is horizontal and across the arm's vertical plane. An arm hanging (or pointing)
        # within 11.5 degrees of vertical has no clear plane: it turns, continuously, towards
        # being raised sideways (there the shift is exact only to first order).
        flat = u * torch.tensor([1.0, 1.0, 0.0], dtype=dtype)
        reach = 0.2 * u.norm(dim=-1, keepdim=True)
        sideways = (1 - flat.norm(dim=-1, keepdim=True) / reach).clamp(0, 1) * reach
        plane = flat + sideways * torch.stack([left, -left], -2)
        axis = unit(torch.cross(plane, UP.to(dtype).expand_as(u), dim=-1))
        # Clamped to keep the arm between 5 and 175 degrees, never turned against the asked direction.
        lowest, highest = (np.radians(5.0) - elevation).clamp(max=0), (np.radians(175.0) - elevation).clamp(min=0)
        angle = torch.clamp(radians[..., None], lowest, highest) * on
        return turn_subtrees(deltas, (J["left_shoulder"], J["right_shoulder"]), axis_rotation(axis, angle)), root
    if kind == "lean":
        return turn_subtree(deltas, J["spine1"], axis_rotation(left, radians)), root
    if kind == "head_turn":
        return turn_subtree(deltas, J["neck"], axis_rotation(UP.to(dtype).expand_as(left), radians)), root
    if kind == "head_pitch":
        across = unit(joints[..., J["left_eye"], :] - joints[..., J["right_eye"], :])
        return turn_subtree(deltas, J["neck"], axis_rotation(across, -radians)), root
    if kind == "arm_swing":  # forward angles spread about their mean by the factor
        factor = 1 + (torch.as_tensor(np.asarray(amount, np.float64), dtype=dtype)[:, None] - 1) * share
        angle = torch.deg2rad(torch.stack([_arm_sagittal(joints, s) for s in ("left", "right")], -1))
        shift = (factor[..., None] - 1) * (angle - angle.mean(1, keepdim=True)) * on
        turns = axis_rotation(left[..., None, :].expand(shift.shape + (3,)), -shift)
        return turn_subtrees(deltas, (J["left_shoulder"], J["right_shoulder"]), turns), root
    if kind == "kick_height":  # frames near the peak lifted, monotonically: the peak rises exactly
        angle = torch.stack([_leg_sagittal(joints, s) for s in ("left", "right")], -1)
        x = ((angle - (angle.amax(1, keepdim=True) - 30.0)) / 30.0).clamp(0, 1)
        lift = radians[..., None] * x * x * (3 - 2 * x) * on
        turns = axis_rotation(left[..., None, :].expand(lift.shape + (3,)), -lift)
        return turn_subtrees(deltas, (J["left_hip"], J["right_hip"]), turns), root
    ankles = joints[..., [J["left_ankle"], J["right_ankle"]], :]
    if kind == "crouch":
        lowered = root + a[..., None] * UP.to(dtype)
        return _place_ankles(deltas, lowered, ankles, left), lowered
    if kind == "stance":
        targets = ankles + 0.5 * a[..., None, None] * torch.stack([left, -left], -2)
        drop = _needed_drop(joints, targets)                                 # (n,)
        lowered = root - (drop[:, None] * share)[..., None] * UP.to(dtype)
        return _place_ankles(deltas, lowered, targets, left), lowered
    raise ValueError(f"adjust does not handle {kind!r}")


def _needed_drop(joints: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """(n,) how far the pelvis must come down for both legs to reach ``targets`` in every frame."""
    v = targets - joints[..., _LEGS[:, 0], :]                                    # (n, T, 2, 3)
    longest = torch.as_tensor(0.995 * (_THIGH + _SHIN), dtype=joints.dtype)
    room = (longest ** 2 - (v[..., :2] ** 2).sum(-1)).clamp_min(0).sqrt()
    return (-v[..., 2] - room).clamp_min(0).amax((-1, -2))


def feasible(kind: str, joints: torch.Tensor, side: np.ndarray) -> torch.Tensor:
    """(n, A) which of ``KINDS[kind].amounts`` keep every frame of (n, T, 28, 3) in a range where
    the edit is exact (no clamped arm, a reachable stance, an arm that swings at all, a kick
    that stays below straight up)."""
    amounts = torch.tensor(KINDS[kind].amounts, dtype=joints.dtype)
    n = joints.shape[0]
    ok = torch.ones(n, len(amounts), dtype=torch.bool)
    if kind in ("arm_raise", "arm_swing"):
        for s in ("left", "right"):
            on = torch.from_numpy(np.isin(side, (s, "both")))[:, None]
            if kind == "arm_raise":
                e = _arm_elevation(joints, s)
                fits = torch.where(amounts > 0, e.amax(-1, keepdim=True) + amounts <= 170.0,
                                   e.amin(-1, keepdim=True) + amounts >= 5.0)
            else:
                fits = (_arm_sagittal(joints, s).std(-1, keepdim=True) >= 4.0).expand(n, len(amounts))
            ok &= fits | ~on
    elif kind == "kick_height":
        # A leg's forward angle wraps at 180 degrees (straight up); a kick already near it has no
        # higher to go (training and test sets held kicks at 162-179 degrees asked for +30).
        for s in ("left", "right"):
            on = torch.from_numpy(side == s)[:, None]
            ok &= (_leg_sagittal(joints, s).amax(-1, keepdim=True) + amounts <= 170.0) | ~on
    elif kind in ("lean", "head_turn", "head_pitch"):
        limit = {"lean": 75.0, "head_turn": 85.0, "head_pitch": 70.0}[kind]
        v = series(kind, joints)
        ok = (v.amax(-1, keepdim=True) + amounts <= limit) & (v.amin(-1, keepdim=True) + amounts >= -limit)
    elif kind == "stance":
        ok = (amounts > 0) | (_stance_width(joints).amin(-1, keepdim=True) + amounts >= 0.08)
    elif kind == "crouch":
        for k in range(2):
            v = joints[..., _LEGS[k, 2], :] - joints[..., _LEGS[k, 0], :]
            raised = (v[..., None, :] - amounts[:, None] * UP.to(joints.dtype)).norm(dim=-1)   # (n, T, A)
            longest, shortest = _THIGH[k] + _SHIN[k], abs(_THIGH[k] - _SHIN[k])
            ok &= ((raised <= 0.99 * longest) & (raised >= shortest + 0.15)).all(1)
    return ok


def warp_times(amount: np.ndarray, profile: np.ndarray) -> np.ndarray:
    """(n, T) source frame offsets of a target played ``amount`` (n,) times as fast, the speed
    change following ``profile`` (n, T): a faster target covers more source frames."""
    rate = 1.0 + (np.asarray(amount, np.float64)[:, None] - 1.0) * profile
    return np.concatenate([np.zeros((len(rate), 1)), np.cumsum(rate[:, 1:], axis=1)], axis=1)


def kick_peaks(joints: np.ndarray, min_angle: float = 45.0, support_height: float = 0.2) -> list[tuple[int, str]]:
    """(frame, side) of every kick in (T, 28, 3) keypoints: a leg's forward angle peaking above
    ``min_angle`` degrees while the other foot stands on the ground (not hanging, sitting or
    jumping), at most one peak per leg within 5 frames."""
    j = torch.as_tensor(joints, dtype=torch.float64)
    peaks = []
    for side, other in (("left", "right"), ("right", "left")):
        angle = _leg_sagittal(j, side).numpy()
        standing = joints[:, J[f"{other}_ankle"], 2] < support_height
        for t in np.argsort(-angle):
            if angle[t] < min_angle:
                break
            if standing[t] and all(abs(t - f) >= 5 for f, s in peaks if s == side):
                peaks.append((int(t), side))
    return sorted(peaks)
