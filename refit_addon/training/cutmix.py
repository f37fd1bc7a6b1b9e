"""MotionCutMix: body-part replacement triplets composed online (the main paper's MotionCutMix, appendix D.1).

A donor clip's body part is blended into a base clip: source = the base, target = the base
with the donor's part, instruction = what the donor's part does (from its labels). Blending
happens on parent-relative rotations, L_j = D_parent^T D_j, so a replaced arm keeps the
donor's motion *relative to the base's chest* and stays attached:
D_new_arm = D_base_spine3 @ D_donor_spine3^T @ D_donor_arm (the torso hangs from the
pelvis' heading instead, see ``_parent_relative``). Forward kinematics afterwards
keeps every bone's length. The part's mask is soft: at each boundary of the part the child
joint's weight is feathered (1 - softness inside the part, softness outside), all other
joints are 0 or 1. When the part holds the pelvis (lower body), the donor brings its root
trajectory too, shifted and turned so its first frame starts where the base's does
(``registration``, which also places a style pair's target on its source).

Donors are the labelled gestures, kicks, bows and locomotion of the Bandai clips:
``donor_segments`` finds the frames where the labelled part is actually doing it.
"""

from __future__ import annotations

import numpy as np
import torch

from ..core import keypoints as kp
from ..core.canonical import blender_to_model, facing_angle
from . import adjustments, body

#: Parts MotionCutMix replaces (the STANCE mask names, appendix D.1).
PARTS = ("upper_body", "lower_body", "left_arm", "right_arm", "both_arms")


def _boundaries(part: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(22,) float masks of a part: its joints, and the joints just inside / just outside it."""
    inside = np.zeros(kp.NUM_BODY_JOINTS, bool)
    inside[[j for j in kp.BODY_PARTS[part] if j < kp.NUM_BODY_JOINTS]] = True
    parent_inside = inside[np.array(kp.BODY_PARENTS).clip(min=0)]
    crossing = inside != parent_inside
    crossing[0] = False
    return inside.astype(float), (crossing & inside).astype(float), (crossing & ~inside).astype(float)


_BOUNDARIES = {part: _boundaries(part) for part in PARTS}


def part_weights(part: str, softness) -> np.ndarray:
    """(..., 22) per-joint donor weight of a part, feathered by ``softness`` (...) in [0, 0.5] at
    its boundary: the child joint of each part/rest edge gets 1 - softness inside, softness outside."""
    inside, edge_in, edge_out = _BOUNDARIES[part]
    s = np.asarray(softness, np.float64)[..., None]
    return inside - s * edge_in + s * edge_out


_SPINE1 = kp.KEYPOINT_INDEX["spine1"]


def _pelvis_heading(deltas: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) the turn about Z of the pelvis (its forward, -Y at rest, made horizontal)."""
    forward = -deltas[..., 0, :, 1]
    yaw = torch.atan2(forward[..., 0], -forward[..., 1])
    return body.axis_rotation(body.UP.to(deltas.dtype).expand(yaw.shape + (3,)), yaw)


def _parent_relative(deltas: torch.Tensor) -> torch.Tensor:
    """Each joint's world delta relative to its parent's; the root's is its own.

    The torso (spine1) is taken relative to the pelvis' heading, not its tilt: a bow is
    mostly hip flexion, so a transplanted upper body must keep its lean in the world, not
    relative to a pelvis it no longer has (and a base's torso keeps its lean on a donor's legs).
    """
    parents = np.array(kp.BODY_PARENTS)
    parent = deltas[..., parents.clip(min=0), :, :].clone()
    parent[..., _SPINE1, :, :] = _pelvis_heading(deltas)
    local = parent.transpose(-1, -2) @ deltas
    local[..., 0, :, :] = deltas[..., 0, :, :]
    return local


def _compose(local: torch.Tensor) -> torch.Tensor:
    """World deltas from ``_parent_relative`` ones, root first."""
    out = [local[..., 0, :, :]]
    for j in range(1, kp.NUM_BODY_JOINTS):
        parent = _pelvis_heading(out[0][..., None, :, :]) if j == _SPINE1 else out[kp.BODY_PARENTS[j]]
        out.append(parent @ local[..., j, :, :])
    return torch.stack(out, -3)


def _facing(deltas: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """(n,) facing of single frames (n, 22, 3, 3), (n, 3) as canonicalization measures it.

    ``canonical.facing_angle`` is a yaw about model +Y, which is the same angle about Blender +Z.
    """
    joints = body.keypoints(deltas, root).numpy()
    return torch.from_numpy(facing_angle(blender_to_model(joints))).to(deltas.dtype)


def registration(deltas: torch.Tensor, root: torch.Tensor, ref_deltas: torch.Tensor, ref_root: torch.Tensor):
    """The turn about Z (n, 3, 3) and the moved pelvis path (n, T, 3) that put a motion's first
    frame (deltas (n, 22, 3, 3), path (n, T, 3)) where a reference frame (n, 22, 3, 3), (n, 3)
    faces and stands; heights are kept. The motion's world deltas turn by ``turn @ D``."""
    yaw = _facing(ref_deltas, ref_root) - _facing(deltas, root[:, 0])
    turn = body.axis_rotation(body.UP.to(deltas.dtype).expand(len(yaw), 3), yaw)
    flat = torch.tensor([1.0, 1.0, 0.0], dtype=root.dtype)
    moved = ((root - root[:, :1] * flat) @ turn.transpose(-1, -2)) + ref_root[:, None] * flat
    return turn, moved


def cut_mix(base: tuple[torch.Tensor, torch.Tensor], donor: tuple[torch.Tensor, torch.Tensor],
            weights: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Base motion with the donor's part: (deltas (n, T, 22, 3, 3), pelvis (n, T, 3)) each,
    ``weights`` (n, 22) from ``part_weights``. A pelvis weight of 1 takes the donor's root path."""
    base_d, base_root = base
    turn, donor_root = registration(donor[0][:, 0], donor[1], base_d[:, 0], base_root[:, 0])
    base_local, donor_local = _parent_relative(base_d), _parent_relative(donor[0])
    donor_local[:, :, 0] = turn[:, None] @ donor_local[:, :, 0]   # parent-relative rotations ignore the turn
    w = weights.to(base_d.dtype)
    local = torch.where((w >= 1.0)[:, None, :, None, None], donor_local, base_local)
    sample, joint = torch.nonzero((w > 0) & (w < 1), as_tuple=True)   # feathered joints only
    if len(sample):
        local[sample, :, joint] = body.blend_rotations(base_local[sample, :, joint], donor_local[sample, :, joint],
                                                       w[sample, joint][:, None].expand(-1, base_d.shape[1]))
    takes_root = w[:, None, 0, None]
    return _compose(local), (1 - takes_root) * base_root + takes_root * donor_root


# ---------------------------------------------------------------------------------------------
# Donors

#: content -> (action, side); side None: found from the motion.
DONOR_CONTENTS: dict[str, tuple[str, str | None]] = {
    "wave-left-hand": ("wave", "left"), "wave-right-hand": ("wave", "right"), "wave-both-hands": ("wave", "both"),
    "raise-up-left-hand": ("raise", "left"), "raise-up-right-hand": ("raise", "right"),
    "raise-up-both-hands": ("raise", "both"),
    "bye": ("bye", None), "byebye": ("byebye", None), "call": ("call", None), "guide": ("guide", None),
    "respond": ("respond", None), "punch": ("punch", None), "slash": ("slash", None),
    "bow": ("bow", ""), "kick": ("kick", None),
    "walk": ("walk", ""), "run": ("run", ""), "dash": ("run", ""), "walk-back": ("walk-back", ""),
    "walk-left": ("walk-left", ""), "walk-right": ("walk-right", ""),
    "walk-turn-left": ("walk-turn-left", ""), "walk-turn-right": ("walk-turn-right", ""),
}
_ARM_ACTIONS = ("wave", "raise", "bye", "byebye", "call", "guide", "respond", "punch", "slash")


def donor_parts(action: str, side: str) -> tuple[tuple[str, float], ...]:
    """(part, probability) a donor's action is transplanted with."""
    if action in _ARM_ACTIONS:
        arm = {"left": "left_arm", "right": "right_arm", "both": "both_arms"}[side]
        return ((arm, 0.7), ("upper_body", 0.3))
    if action == "bow":
        return (("upper_body", 1.0),)
    return (("lower_body", 1.0),)


def _runs(active: np.ndarray, min_length: int) -> list[tuple[int, int]]:
    """[begin, end) of runs of True at least ``min_length`` long."""
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    return [(int(b), int(e)) for b, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
            if e - b >= min_length]


def _dilate(active: np.ndarray, frames: int) -> np.ndarray:
    kernel = np.ones(2 * frames + 1)
    return np.convolve(active.astype(np.float64), kernel, mode="same") > 0


def donor_segments(content: str, joints: np.ndarray, fps: float = adjustments.FPS,
                   min_length: int = 5) -> list[tuple[int, int, str, str]]:
    """(begin, end, action, side) of the frames where a clip's labelled part performs its action.

    Arms are active while the upper arm is raised 45 degrees or more, a bow while the torso
    pitches 25 degrees forward, a kick while a leg swings 40 degrees forward, locomotion
    while the pelvis moves at 0.4 m/s. Unlabelled sides come from which arm is active; both
    arms when each is active for half of the segment.
    """
    if content not in DONOR_CONTENTS:
        return []
    action, side = DONOR_CONTENTS[content]
    j = torch.as_tensor(joints, dtype=torch.float64)
    if action in _ARM_ACTIONS:
        raised = {s: adjustments.series("arm_raise", j, s).numpy() >= 45.0 for s in ("left", "right")}
        if side is None:
            out = []
            for b, e in _runs(_dilate(raised["left"] | raised["right"], 2), min_length):
                share = {s: raised[s][b:e].mean() for s in raised}
                found = "both" if min(share.values()) >= 0.5 else max(share, key=share.get)
                out.append((b, e, action, found))
            return out
        active = raised["left"] & raised["right"] if side == "both" else raised[side]
        return [(b, e, action, side) for b, e in _runs(_dilate(active, 2), min_length)]
    if action == "bow":
        active = adjustments.series("lean", j).numpy() >= 25.0
        return [(b, e, action, "") for b, e in _runs(_dilate(active, 2), min_length)]
    if action == "kick":
        out = []
        for s in ("left", "right"):
            active = adjustments.series("kick_height", j, s).numpy() >= 40.0
            out += [(b, e, action, s) for b, e in _runs(_dilate(active, 3), min_length)]
        return sorted(out)
    speed = np.linalg.norm(np.gradient(joints[:, 0, :2], axis=0), axis=-1) * fps
    return [(b, e, action, "") for b, e in _runs(speed >= 0.4, min_length)]
