"""Write a fitted pose back as a new action: ``<source>.refit`` (``.refit.001`` ..., ``.refit2`` for a result edited again), the source untouched.

Three named passes over plain arrays, then one pass over F-curves:

1. ``solve_bases``: world rotations of the mapped bones -> each bone's local basis, through
   the rig's real parent chain. Unmapped parents keep their own animation (their posed
   matrices come from the sampled source); bone locations and scales stay the source's,
   except the root bone's location, which follows the fitted root.
2. ``channel_values``: basis rotations -> the values of each bone's rotation_mode
   (QUATERNION, AXIS_ANGLE, Euler orders), continuous with the source at kept frames:
   sign-continuous quaternions, Euler angles in the turn nearest the previous frame.
3. ``write_action``: copy the source action whole (every F-curve, group, slot, modifier as it
   was), then replace only the edited F-curves' keys on edited frames, in bulk
   (``keyframe_points.add`` + ``foreach_set`` + ``update``). Frames outside the edited
   spans keep the source's keys exactly; a key with the source value is set on the frame
   just outside each span so the curve leaves the span where the source was.

The pose formula assumed throughout is Blender's default bone inheritance:
``pose_b = pose_parent @ inv(rest_parent) @ rest_b @ basis_b`` (inherit rotation and full
scale, local location); ``check_bones`` names mapped bones that break it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.rotations import matrix_to_euler, matrix_to_quaternion
from . import compat
from .read import ArmatureMotion

REFIT_SUFFIX = ".refit"
_REFIT_NAME = re.compile(r"\.refit(\d*)(\.\d{3})?$")


@dataclass
class PoseTrack:
    """What the pose fit produced, in the armature's terms (world space, scene units)."""

    bone_names: tuple[str, ...]     # mapped bones, one per fit joint
    world_rotations: np.ndarray     # (T, J, 3, 3) world orientation of each mapped bone
    root_bone: str                  # the bone whose head follows root_positions (the pelvis)
    root_positions: np.ndarray      # (T, 3) world head position of the root bone


@dataclass
class BoneBasis:
    """Local basis values of one bone over time."""

    rotation: np.ndarray            # (T, 3, 3) basis rotation
    location: np.ndarray | None     # (T, 3) basis location (root bone only), else None


def refit_action_name(source_name: str) -> str:
    """``walk`` -> ``walk.refit``; a result edited again counts its generation, so the chain
    shows: ``walk.refit`` (or a second take, ``walk.refit.001``) -> ``walk.refit2`` -> ``walk.refit3``.
    Another take of the same generation gets Blender's number (``walk.refit2.001``)."""
    match = _REFIT_NAME.search(source_name)
    if match is None:
        return source_name + REFIT_SUFFIX
    generation = int(match.group(1) or 1) + 1
    return source_name[:match.start()] + f"{REFIT_SUFFIX}{generation}"


def check_bones(obj, motion: ArmatureMotion, bone_names) -> None:
    """Raise ValueError if a mapped bone does not inherit the way ``solve_bases`` assumes.

    Inherit Rotation and Local Location are needed; an Inherit Scale other than Full only
    matters (and is refused) under a parent that is scaled somewhere in the motion.
    """
    index = {name: i for i, name in enumerate(motion.bone_names)}
    scale = np.linalg.norm(motion.pose_matrices[..., :3, :3], axis=-2)      # (T, B, 3)
    bad = []
    for name in bone_names:
        bone = obj.data.bones[name]
        parent = motion.parents[index[name]]
        scaled = parent >= 0 and not np.allclose(scale[:, parent], 1.0, atol=1e-4)
        if not bone.use_inherit_rotation or not bone.use_local_location or (
                scaled and bone.inherit_scale != 'FULL'):
            bad.append(name)
    if bad:
        raise ValueError("ReFit needs mapped bones to inherit rotation (and scale, under a scaled parent) and "
                         "use local location; change Bone Properties > Relations for: " + ", ".join(bad))


def _inv(m: np.ndarray) -> np.ndarray:
    return np.linalg.inv(m)


def _orthonormal(m: np.ndarray) -> np.ndarray:
    """Nearest rotation (polar decomposition) of (..., 3, 3) matrices with positive scale."""
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def solve_bases(motion: ArmatureMotion, track: PoseTrack) -> dict[str, BoneBasis]:
    """Local basis rotation (and the root's location) of each mapped bone at every sampled frame."""
    mapped = {name: j for j, name in enumerate(track.bone_names)}
    src = motion.pose_matrices                                       # (T, B, 4, 4)
    rest = motion.rest_matrices                                      # (B, 4, 4)
    world_to_arm = _inv(motion.object_matrices)                      # (T, 4, 4)
    root_head = np.concatenate([track.root_positions, np.ones((len(src), 1))], -1)
    root_head = (world_to_arm @ root_head[..., None])[..., :3, 0]    # (T, 3) armature space

    new = src.copy()
    changed = np.zeros(len(motion.bone_names), dtype=bool)
    out: dict[str, BoneBasis] = {}
    for b in _parents_first(motion.parents):
        p = motion.parents[b]
        name = motion.bone_names[b]
        if name not in mapped:
            if p >= 0 and changed[p]:  # follows a changed parent, own animation kept
                new[:, b] = new[:, p] @ _inv(src[:, p]) @ src[:, b]
                changed[b] = True
            continue
        offset = _inv(rest[p]) @ rest[b] if p >= 0 else rest[b]     # (4, 4)
        eye = np.broadcast_to(np.eye(4), src[:, b].shape)
        src_frame = (src[:, p] if p >= 0 else eye) @ offset         # (T, 4, 4) basis frame, source
        new_frame = (new[:, p] if p >= 0 else eye) @ offset         # (T, 4, 4) basis frame, edited
        src_basis = _inv(src_frame) @ src[:, b]
        scale = np.linalg.norm(src_basis[:, :3, :3], axis=-2)       # (T, 3) basis scale, kept
        arm_rot = world_to_arm[:, :3, :3] @ track.world_rotations[:, mapped[name]]
        arm_rot = _orthonormal(arm_rot)                              # (T, 3, 3) armature space
        basis_rot = _orthonormal(_inv(new_frame[:, :3, :3]) @ arm_rot)
        location = None
        loc = src_basis[:, :3, 3]
        if name == track.root_bone and not motion.connected[b]:
            head = np.concatenate([root_head, np.ones((len(src), 1))], -1)
            loc = (_inv(new_frame) @ head[..., None])[..., :3, 0]
            location = loc
        basis = np.tile(np.eye(4), (len(src), 1, 1))
        basis[:, :3, :3] = basis_rot * scale[:, None, :]
        basis[:, :3, 3] = loc
        new[:, b] = new_frame @ basis
        changed[b] = True
        out[name] = BoneBasis(basis_rot, location)
    return out


def _parents_first(parents: np.ndarray) -> list[int]:
    order, seen = [], set()

    def visit(b):
        if b in seen:
            return
        if parents[b] >= 0:
            visit(parents[b])
        seen.add(b)
        order.append(b)

    for b in range(len(parents)):
        visit(b)
    return order


# ---------------------------------------------------------------------------------------------
# Rotation modes


def _euler_candidates(m: np.ndarray, order: str) -> np.ndarray:
    """(T, 2, 3) the two Euler solutions of (T, 3, 3) in Blender's ``order``, stored x, y, z."""
    rev = order[::-1]  # Blender 'XYZ' is R = Rz @ Ry @ Rx: core order 'ZYX'
    first_mid_last = matrix_to_euler(m, rev)                         # angles about rev[0], rev[1], rev[2]
    alt = first_mid_last + np.array([np.pi, 0.0, np.pi])
    alt[..., 1] = np.pi - first_mid_last[..., 1]
    both = np.stack([first_mid_last, alt], -2)                       # (T, 2, 3)
    to_xyz = [rev.index(c) for c in "XYZ"]
    return both[..., to_xyz]


def _wrap_near(angles: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Angles shifted by whole turns to lie within pi of ``ref``."""
    return angles - 2 * np.pi * np.round((angles - ref) / (2 * np.pi))


def channel_values(mode: str, rotation: np.ndarray, source: dict[str, np.ndarray],
                   keep: np.ndarray) -> tuple[str, np.ndarray]:
    """Rotation channel name and (T, width) values for one bone in ``mode``.

    ``source`` holds the bone's sampled channel values (T, width) per channel name; kept
    frames take those, edited frames the fit's, each continuous with the frame before.
    """
    t = len(rotation)
    if mode in ('QUATERNION', 'AXIS_ANGLE'):
        q = matrix_to_quaternion(rotation)                           # (T, 4) w >= 0
        src = source["rotation_quaternion"]
        if mode == 'AXIS_ANGLE':
            src = _axis_angle_to_quaternion(source["rotation_axis_angle"])
        out = np.empty_like(q)
        for i in range(t):
            if keep[i]:
                out[i] = src[i]
                continue
            ref = out[i - 1] if i else src[0]
            out[i] = -q[i] if np.dot(q[i], ref) < 0 else q[i]
        if mode == 'QUATERNION':
            return "rotation_quaternion", out
        values = _quaternion_to_axis_angle(out, source["rotation_axis_angle"])
        values[keep] = source["rotation_axis_angle"][keep]
        return "rotation_axis_angle", values
    candidates = _euler_candidates(rotation, mode)                   # (T, 2, 3)
    src = source["rotation_euler"]
    out = np.empty((t, 3))
    for i in range(t):
        if keep[i]:
            out[i] = src[i]
            continue
        ref = out[i - 1] if i else src[0]
        near = _wrap_near(candidates[i], ref)                        # (2, 3)
        out[i] = near[np.argmin(np.abs(near - ref).sum(-1))]
    return "rotation_euler", out


def _axis_angle_to_quaternion(aa: np.ndarray) -> np.ndarray:
    """Blender axis-angle (angle, x, y, z) -> (w, x, y, z)."""
    axis = aa[..., 1:] / np.linalg.norm(aa[..., 1:], axis=-1, keepdims=True).clip(1e-12)
    half = aa[..., :1] / 2
    return np.concatenate([np.cos(half), np.sin(half) * axis], -1)


def _quaternion_to_axis_angle(q: np.ndarray, source: np.ndarray) -> np.ndarray:
    """Sign-continuous quaternions -> (angle, x, y, z); a zero rotation keeps the previous axis."""
    norm = np.linalg.norm(q[..., 1:], axis=-1)
    angle = 2 * np.arctan2(norm, q[..., 0])
    out = np.empty((len(q), 4))
    for i in range(len(q)):
        if norm[i] > 1e-9:
            axis = q[i, 1:] / norm[i]
        else:
            axis = out[i - 1, 1:] if i else source[0, 1:]
        out[i, 0], out[i, 1:] = angle[i], axis
    return out


# ---------------------------------------------------------------------------------------------
# F-curves

#: Keyframe properties copied from a source key, with their foreach widths and dtypes.
_KEY_FIELDS = (("co", 2, np.float32), ("handle_left", 2, np.float32), ("handle_right", 2, np.float32),
               ("interpolation", 1, np.int32), ("handle_left_type", 1, np.int32),
               ("handle_right_type", 1, np.int32), ("easing", 1, np.int32), ("type", 1, np.int32),
               ("back", 1, np.float32), ("amplitude", 1, np.float32), ("period", 1, np.float32))


def _read_keys(fcurve) -> dict[str, np.ndarray]:
    n = len(fcurve.keyframe_points)
    keys = {}
    for name, width, dtype in _KEY_FIELDS:
        buf = np.empty(n * width, dtype=dtype)
        fcurve.keyframe_points.foreach_get(name, buf)
        keys[name] = buf.reshape(n, width) if width > 1 else buf
    return keys


def _enum_value(prop: str, identifier: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties[prop].enum_items[identifier].value


def _new_keys(frames: np.ndarray, values: np.ndarray) -> dict[str, np.ndarray]:
    """Linear keys (every frame is keyed, so linear is exact at frames and never overshoots)."""
    n = len(frames)
    co = np.stack([frames, values], -1).astype(np.float32)
    return {
        "co": co, "handle_left": co.copy(), "handle_right": co.copy(),
        "interpolation": np.full(n, _enum_value("interpolation", 'LINEAR'), np.int32),
        "handle_left_type": np.full(n, _enum_value("handle_left_type", 'AUTO_CLAMPED'), np.int32),
        "handle_right_type": np.full(n, _enum_value("handle_right_type", 'AUTO_CLAMPED'), np.int32),
        "easing": np.full(n, _enum_value("easing", 'AUTO'), np.int32),
        "type": np.full(n, _enum_value("type", 'KEYFRAME'), np.int32),
        "back": np.full(n, 1.70158, np.float32), "amplitude": np.full(n, 0.8, np.float32),
        "period": np.full(n, 4.1, np.float32),
    }


def edited_spans(frames: np.ndarray, keep: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of edited (not kept) frames as inclusive (first, last) scene frames."""
    edited = np.concatenate([[False], ~np.asarray(keep, dtype=bool), [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(edited) == 1)          # first edited index of each run
    ends = np.flatnonzero(np.diff(edited) == -1) - 1       # last edited index of each run
    return [(int(frames[a]), int(frames[b])) for a, b in zip(starts, ends)]


def _merge_keys(old: dict[str, np.ndarray], frames: np.ndarray, values: np.ndarray,
                keep: np.ndarray, spans: list[tuple[int, int]]) -> dict[str, np.ndarray]:
    """Source keys outside the edited spans + fitted keys inside + source-valued keys at the span edges."""
    x = old["co"][:, 0]
    inside = np.zeros(len(x), dtype=bool)
    for a, b in spans:
        inside |= (x >= a) & (x <= b)
    keep_old = {k: v[~inside] for k, v in old.items()}
    edited = ~keep
    parts = [keep_old, _new_keys(frames[edited], values[edited])]
    # Edge keys: the first kept frame on each side of a span gets the source value, unless
    # the source already has a key there, so the curve outside the span starts where it was.
    # A right-edge key carries on the source's interpolation of the segment it sits in.
    position = {int(f): i for i, f in enumerate(frames)}
    linear = _enum_value("interpolation", 'LINEAR')
    edges, interpolation = [], []
    for a, b in spans:
        for f, right in ((a - 1, False), (b + 1, True)):
            i = position.get(f)
            if i is None or not keep[i] or np.any(np.abs(keep_old["co"][:, 0] - f) < 1e-4):
                continue
            before = np.flatnonzero(x < f)
            edges.append(i)
            interpolation.append(old["interpolation"][before[-1]] if right and len(before) else linear)
    if edges:
        edge = _new_keys(frames[edges], values[edges])
        edge["interpolation"] = np.asarray(interpolation, dtype=np.int32)
        parts.append(edge)
    merged = {k: np.concatenate([p[k] for p in parts]) for k in old}
    order = np.argsort(merged["co"][:, 0], kind="stable")
    return {k: v[order] for k, v in merged.items()}


def _set_keys(fcurve, keys: dict[str, np.ndarray]) -> None:
    points = fcurve.keyframe_points
    points.clear()
    points.add(len(keys["co"]))
    for name, _, dtype in _KEY_FIELDS:
        points.foreach_set(name, np.ascontiguousarray(keys[name], dtype=dtype).ravel())
    fcurve.update()


def write_action(obj, motion: ArmatureMotion, source_action, track: PoseTrack,
                 keep: np.ndarray, *, slot_id: str | None = None, name: str | None = None):
    """A new action: ``source_action`` with the mapped bones' keys replaced on frames not kept.

    ``keep`` (T,) bool marks sampled frames whose source keys stay (outside every edit).
    Assigns the new action to ``obj`` and returns it; on any failure nothing is left behind.
    """
    keep = np.asarray(keep, dtype=bool)
    bases = solve_bases(motion, track)
    spans = edited_spans(motion.frames, keep)
    bone_index = {n: i for i, n in enumerate(motion.bone_names)}
    frames = motion.frames.astype(np.float64)

    curves: list[tuple[str, int, str, np.ndarray]] = []   # (data_path, index, group, values (T,))
    for bone, basis in bases.items():
        pb = obj.pose.bones[bone]
        b = bone_index[bone]
        source = {k: v[:, b] for k, v in motion.channels.items()}
        channel, values = channel_values(pb.rotation_mode, basis.rotation, source, keep)
        path = pb.path_from_id(channel)
        curves += [(path, i, bone, values[:, i]) for i in range(values.shape[1])]
        if basis.location is not None:
            loc = np.where(keep[:, None], source["location"], basis.location)
            curves += [(pb.path_from_id("location"), i, bone, loc[:, i]) for i in range(3)]

    action = compat.copy_action(source_action, name or refit_action_name(source_action.name))
    try:
        existing = {(fc.data_path, fc.array_index): fc for fc in compat.fcurves(action, slot_id)}
        for path, i, group, values in curves:
            fcurve = existing.get((path, i)) or compat.new_fcurve(action, slot_id, path, i, group)
            old = _read_keys(fcurve)
            if not len(old["co"]):
                old = _new_keys(np.empty(0), np.empty(0))
            _set_keys(fcurve, _merge_keys(old, frames, values, keep, spans))
        compat.assign_action(obj, action, slot_id)
    except BaseException:
        compat.assign_action(obj, source_action, slot_id)
        bpy.data.actions.remove(action)
        raise
    return action
