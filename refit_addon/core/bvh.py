"""BVH motion files: read into Blender world (Z up, metres), write back (Y up, centimetres).

Our own parser rather than a PyPI one (bvh, bvhio, pymo), for three reasons:

* Speed. Training reads all 3,076 Bandai Namco files. Those parsers walk the frames in Python
  (per value or per joint and frame); here the hierarchy is parsed line by line, the motion
  block is parsed by one ``np.loadtxt`` (numpy's C reader) and every channel layout becomes
  index arrays, so the per-frame work is vectorized numpy (all 3,076 files in about 8 s).
* The CMU / iClone root quirk. Those files store root position channels *relative to the
  root OFFSET* (world = OFFSET + channel), the opposite of the usual convention where the
  channels replace the offset; no parser we know offers the choice (``root_position``).
* Channel layouts per joint. Bandai gives every joint 6 channels (position + ZXY rotation),
  CMU gives the root 6 (ZYX) and the rest 3. Each joint keeps its own channel list here, in
  any order, and position channels on any joint become per-frame local translations.

Axes follow Blender's BVH importer with its default axis_forward='-Z', axis_up='Y': a +90
degree rotation about X, (x, y, z)_bvh -> (x, -z, y)_blender, so positions become C p, local
rotations C R C^T, offsets C offset.
"""

from __future__ import annotations

import io
import os
import re
from dataclasses import dataclass, field

import numpy as np

from .rotations import euler_to_matrix_numpy, make_sign_continuous, matrix_to_euler, matrix_to_quaternion
from .skeleton import Skeleton, forward_kinematics

#: BVH (Y up) -> Blender (Z up): (x, y, z) -> (x, -z, y).
BVH_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}
_MOTION_HEADER = re.compile(rb"MOTION\s+Frames:\s*(\d+)\s+Frame\s+Time:\s*(\S+)")
_FOOT_NAME = re.compile(r"foot|toe|ankle|heel", re.IGNORECASE)


@dataclass
class BvhMotion:
    """A BVH clip in Blender world (Z up, metres); the skeleton's rest rotations are identity.

    ``local_translations[t, j]`` is joint j's translation in its parent's frame at frame t:
    its position channels where it has them, else its OFFSET. For the root it is the world
    position. ``end_sites`` maps a joint name to its End Site offset (End Sites are not joints).
    """

    skeleton: Skeleton
    local_rotations: np.ndarray     # (T, J, 3, 3)
    local_translations: np.ndarray  # (T, J, 3)
    fps: float
    end_sites: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return self.local_rotations.shape[0]

    @property
    def root_positions(self) -> np.ndarray:
        """(T, 3) world position of the root joint."""
        return self.local_translations[:, 0]

    @classmethod
    def from_pose(cls, skeleton: Skeleton, local_rotations: np.ndarray, root_positions: np.ndarray,
                  fps: float) -> "BvhMotion":
        """A motion from a rig pose (as ``forward_kinematics`` takes it), ready for ``write_bvh``.

        BVH has no rest rotations, so each is baked into its joint's local rotation
        (rest @ R): world transforms are unchanged, only the meaning of "zero rotation" moves.
        """
        local_rotations = np.asarray(local_rotations, dtype=np.float64)
        n_frames = local_rotations.shape[0]
        translations = np.repeat(skeleton.offsets[None], n_frames, axis=0)
        translations[:, 0] = root_positions
        bvh_skeleton = Skeleton(skeleton.names, skeleton.parents, skeleton.offsets)
        return cls(bvh_skeleton, skeleton.rest_rotations @ local_rotations, translations, fps)

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """World rotations (T, J, 3, 3) and positions (T, J, 3), honouring per-frame translations."""
        return forward_kinematics(self.skeleton, self.local_rotations, self.local_translations[:, 0],
                                  self.local_translations)

    def local_quaternions(self) -> np.ndarray:
        """(T, J, 4) local rotations as (w, x, y, z), sign-continuous over time (safe to interpolate)."""
        return make_sign_continuous(matrix_to_quaternion(self.local_rotations), axis=0)


# --------------------------------------------------------------------------------------------
# Reading

@dataclass
class _Hierarchy:
    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[list[float]] = field(default_factory=list)
    channels: list[list[str]] = field(default_factory=list)
    end_sites: dict[str, list[float]] = field(default_factory=dict)


def _parse_hierarchy(text: str) -> _Hierarchy:
    """Joints, offsets and channel lists from the HIERARCHY block, whatever the line layout."""
    h = _Hierarchy()
    open_blocks: list[int | tuple[str, int]] = []  # joint index, or ("end", parent) for an End Site
    declared: int | tuple[str, int] | None = None
    for line in text.splitlines():
        tokens = line.split()
        while tokens:
            keyword = tokens.pop(0)
            if keyword in ("ROOT", "JOINT"):
                name_tokens = []
                while tokens and tokens[0] != "{":
                    name_tokens.append(tokens.pop(0))
                h.names.append(" ".join(name_tokens))
                h.parents.append(open_blocks[-1] if open_blocks else -1)
                h.offsets.append([0.0, 0.0, 0.0])
                h.channels.append([])
                declared = len(h.names) - 1
            elif keyword == "End":
                tokens = tokens[1:]  # "Site"
                declared = ("end", open_blocks[-1])
            elif keyword == "{":
                open_blocks.append(declared)
            elif keyword == "}":
                open_blocks.pop()
            elif keyword == "OFFSET":
                offset = [float(v) for v in tokens[:3]]
                tokens = tokens[3:]
                block = open_blocks[-1]
                if isinstance(block, tuple):
                    h.end_sites[h.names[block[1]]] = offset
                else:
                    h.offsets[block] = offset
            elif keyword == "CHANNELS":
                count = int(tokens[0])
                h.channels[open_blocks[-1]] = tokens[1:1 + count]
                tokens = tokens[1 + count:]
            elif keyword != "HIERARCHY":
                raise ValueError(f"unexpected token {keyword!r} in BVH hierarchy")
    if not h.names:
        raise ValueError("BVH file has no ROOT joint")
    return h


#: A BVH rotation about axis a is a Blender rotation about C a (C R C^T): X -> X, Y -> Z, Z -> -Y.
_BVH_ROTATION_AXIS_IN_BLENDER = {"X": ("X", 1.0), "Y": ("Z", 1.0), "Z": ("Y", -1.0)}


def _channel_layout(h: _Hierarchy):
    """Channel lists -> index arrays, so each frame-wide step is one numpy operation.

    Returns a (K, 3) int array of (joint, BVH axis, column), one row per position channel, and
    per Blender Euler order the joints using it, their angle columns (K, 3) and the sign each
    angle takes in Blender axes.
    """
    position_channels: list[tuple[int, int, int]] = []
    euler_groups: dict[str, tuple[list[int], list[list[int]], list[list[float]]]] = {}
    column = 0
    for j, channels in enumerate(h.channels):
        order, columns, signs = "", [], []
        for name in channels:
            axis, kind = name[0].upper(), name[1:].lower()
            if kind == "position":
                position_channels.append((j, _AXIS_INDEX[axis], column))
            elif kind == "rotation":
                blender_axis, sign = _BVH_ROTATION_AXIS_IN_BLENDER[axis]
                order += blender_axis
                columns.append(column)
                signs.append(sign)
            else:
                raise ValueError(f"unknown BVH channel {name!r} on joint {h.names[j]!r}")
            column += 1
        if order:
            group = euler_groups.setdefault(order, ([], [], []))
            group[0].append(j)
            group[1].append(columns)
            group[2].append(signs)
    positions = np.array(position_channels, dtype=np.int64).reshape(-1, 3)
    return positions, {order: (joints, np.array(columns), np.array(signs))
                       for order, (joints, columns, signs) in euler_groups.items()}


def _read_bytes(source) -> bytes:
    if isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as f:
            return f.read()
    data = source.read()
    return data.encode("utf-8") if isinstance(data, str) else data


def _snap_fps(frame_time: float) -> float:
    """1 / frame_time, rounded to a whole rate when the file's few digits are the only difference."""
    fps = 1.0 / frame_time
    return float(round(fps)) if abs(fps - round(fps)) < 1e-2 else fps


def _lowest_foot_height(motion: "BvhMotion") -> float:
    """Lowest height (Blender z) over the clip of the foot/toe/ankle/heel joints (all joints if none)."""
    names = motion.skeleton.names
    feet = [j for j, n in enumerate(names) if _FOOT_NAME.search(n)] or list(range(len(names)))
    _, positions = motion.world_transforms()
    return float(positions[:, feet, 2].min())


def read_frame_info(source) -> tuple[int, float]:
    """(frame count, fps) from the MOTION header alone, without parsing hierarchy or motion."""
    header = _MOTION_HEADER.search(_read_bytes(source))
    if header is None:
        raise ValueError("BVH file has no MOTION / Frames / Frame Time header")
    return int(header.group(1)), _snap_fps(float(header.group(2)))


def check_bvh(source) -> tuple[int, float]:
    """(frames, fps) of a BVH file that a reader can trust, or ValueError saying in one line
    what is wrong and where: an empty or unreadable file, a hierarchy that does not parse, a
    missing or impossible MOTION header (no frames, a Frame Time that is not positive), a
    frame row with another number of values than the hierarchy declares, or values that are
    not numbers."""
    data = _read_bytes(source)
    if not data.strip():
        raise ValueError("the file is empty")
    header = _MOTION_HEADER.search(data)
    if header is None:
        raise ValueError("no MOTION / Frames / Frame Time header: not a BVH file, or cut off before its motion")
    try:
        h = _parse_hierarchy(data[:header.start()].decode("utf-8", errors="replace"))
        _channel_layout(h)
    except (ValueError, IndexError, KeyError) as err:
        raise ValueError(f"the HIERARCHY does not parse: {err}") from None
    n_channels = sum(len(c) for c in h.channels)
    n_frames, frame_time = int(header.group(1)), header.group(2).decode(errors="replace")
    try:
        frame_time = float(frame_time)
    except ValueError:
        raise ValueError(f"Frame Time {frame_time!r} is not a number") from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise ValueError(f"Frame Time {frame_time:g} must be a positive number of seconds")
    if n_frames < 1:
        raise ValueError(f"Frames: {n_frames}: the file holds no motion")
    first_line = data[:header.end()].count(b"\n") + 1
    rows = 0
    for number, line in enumerate(data[header.end():].split(b"\n"), start=first_line):
        values = line.split()
        if not values:
            continue
        if len(values) != n_channels:
            raise ValueError(f"line {number}: {len(values)} values, the hierarchy declares {n_channels} channels")
        try:
            if not np.isfinite(np.array(values, dtype=np.float64)).all():
                raise ValueError
        except ValueError:
            raise ValueError(f"line {number}: not every value is a finite number") from None
        rows += 1
    if rows != n_frames:
        raise ValueError(f"the header says Frames: {n_frames}, the file holds {rows} frame rows (cut off?)")
    return n_frames, _snap_fps(frame_time)


def read_bvh(source, *, scale: float | None = None, root_position: str = "auto",
             drop_first_frame: bool = False) -> BvhMotion:
    """Read a BVH file (path, or text/binary file object) into Blender world.

    ``scale`` multiplies lengths; None picks 0.01 (centimetres to metres) when the rest
    skeleton spans more than 5 units, else 1. ``root_position`` says how the root's position
    channels combine with its OFFSET: "absolute" (they replace it, the BVH norm and what
    Blender's importer does), "relative" (world = OFFSET + channel, the CMU/iClone files), or
    "auto": both readings differ only by the OFFSET shifting the whole clip, so auto takes the
    one whose lowest foot/toe/ankle/heel joint over the clip is nearer height 0 (ties:
    absolute). Position channels on other joints always replace their OFFSET.
    ``drop_first_frame`` removes frame 0 (the T-pose some converters prepend) before that check.
    """
    if root_position not in ("auto", "absolute", "relative"):
        raise ValueError(f"root_position must be 'auto', 'absolute' or 'relative', not {root_position!r}")
    data = _read_bytes(source)
    header = _MOTION_HEADER.search(data)
    if header is None:
        raise ValueError("BVH file has no MOTION / Frames / Frame Time header")
    h = _parse_hierarchy(data[:header.start()].decode("utf-8", errors="replace"))
    n_channels = sum(len(c) for c in h.channels)
    body = data[header.end():]
    # One row per frame; the rows are trusted over the header's frame count.
    frames = np.loadtxt(io.BytesIO(body), dtype=np.float64, ndmin=2) if body.strip() else np.zeros((0, n_channels))
    if frames.shape[1] != n_channels:
        raise ValueError(f"BVH frames hold {frames.shape[1]} values, the hierarchy declares {n_channels} channels")
    if drop_first_frame:
        frames = frames[1:]
    n_frames, n_joints = frames.shape[0], len(h.names)
    offsets = np.asarray(h.offsets, dtype=np.float64)
    parents = np.asarray(h.parents, dtype=np.int64)
    if scale is None:
        rest_positions = offsets.copy()
        for j in range(1, n_joints):
            rest_positions[j] += rest_positions[parents[j]]
        scale = 0.01 if np.ptp(rest_positions, axis=0).max() > 5.0 else 1.0

    position_channels, euler_groups = _channel_layout(h)
    translations = np.repeat(offsets[None], n_frames, axis=0)  # BVH axes, file units
    pos_joint, pos_axis, pos_col = position_channels.T
    translations[:, pos_joint, pos_axis] = frames[:, pos_col]
    translations = translations @ BVH_TO_BLENDER.T * scale

    rotations = np.tile(np.eye(3), (n_frames, n_joints, 1, 1))  # Blender axes
    for order, (joints, columns, signs) in euler_groups.items():
        rotations[:, joints] = euler_to_matrix_numpy(np.radians(frames[:, columns]) * signs, order)

    # "relative" adds the root OFFSET along the root's position channels: the whole clip shifts.
    root_axes = pos_axis[pos_joint == 0]
    root_shift = np.zeros(3)
    root_shift[root_axes] = offsets[0, root_axes]
    root_shift = BVH_TO_BLENDER @ root_shift * scale
    skeleton = Skeleton(tuple(h.names), parents, offsets @ BVH_TO_BLENDER.T * scale)
    end_sites = {name: BVH_TO_BLENDER @ np.asarray(off) * scale for name, off in h.end_sites.items()}
    motion = BvhMotion(skeleton, rotations, translations, _snap_fps(float(header.group(2))), end_sites)
    if root_position == "auto" and root_shift[2] != 0.0 and n_frames:
        lowest = _lowest_foot_height(motion)
        root_position = "relative" if abs(lowest + root_shift[2]) < abs(lowest) else "absolute"
    if root_position == "relative":
        translations[:, 0] += root_shift
    return motion


# --------------------------------------------------------------------------------------------
# Writing

def _depth_first_order(parents: np.ndarray) -> list[int]:
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents[1:], start=1):
        children[p].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def write_bvh(destination, motion: BvhMotion, *, rotation_order: str = "ZXY", scale: float = 100.0,
              decimals: int = 6) -> None:
    """Write ``motion`` (Blender world) as BVH: Y up, lengths times ``scale`` (metres -> cm).

    Joints are written depth-first (BVH requires it), so a skeleton listed otherwise comes
    back reordered; match joints by name. The root gets position channels (absolute: they
    replace its OFFSET), and so does any joint whose translation ever leaves its offset by
    more than 1e-6 of the motion's units; every joint gets ``rotation_order`` rotation
    channels. ``destination`` is a path or a text file object.
    """
    order = rotation_order.upper()
    if sorted(order) != ["X", "Y", "Z"]:
        raise ValueError(f"rotation_order must be a permutation of XYZ, not {rotation_order!r}")
    skeleton = motion.skeleton
    c = BVH_TO_BLENDER
    offsets = skeleton.offsets @ c * scale                      # (J, 3) = C^T offset, row-wise
    translations = motion.local_translations @ c * scale        # (T, J, 3)
    angles = np.degrees(matrix_to_euler(c.T @ motion.local_rotations @ c, order))  # (T, J, 3)
    moves = np.abs(motion.local_translations - skeleton.offsets).max(axis=0).max(axis=-1) > 1e-6
    moves[0] = True

    has_children = np.zeros(len(skeleton), dtype=bool)
    has_children[skeleton.parents[1:]] = True
    rotation_channels = " ".join(f"{a}rotation" for a in order)
    number = f"{{:.{decimals}f}}"
    lines, columns = ["HIERARCHY"], []
    depth_of = {-1: -1}
    depth_first = _depth_first_order(skeleton.parents)
    for k, j in enumerate(depth_first):
        depth = depth_of[skeleton.parents[j]] + 1
        depth_of[j] = depth
        pad = "\t" * depth
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {skeleton.names[j]}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET " + " ".join(number.format(v) for v in offsets[j]))
        if moves[j]:
            lines.append(f"{pad}\tCHANNELS 6 Xposition Yposition Zposition {rotation_channels}")
            columns.append(translations[:, j])
        else:
            lines.append(f"{pad}\tCHANNELS 3 {rotation_channels}")
        columns.append(angles[:, j])
        if not has_children[j]:
            end = motion.end_sites.get(skeleton.names[j], np.zeros(3)) @ c * scale
            lines += [f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET " + " ".join(number.format(v) for v in end),
                      f"{pad}\t}}"]
        # Close this joint's block and any ancestors' blocks that end here.
        next_depth = depth_of[skeleton.parents[depth_first[k + 1]]] + 1 if k + 1 < len(depth_first) else 0
        for closing in range(depth, next_depth - 1, -1):
            lines.append("\t" * closing + "}")
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps:.7g}"]

    table = io.StringIO()
    np.savetxt(table, np.concatenate(columns, axis=1), fmt=f"%.{decimals}f", delimiter=" ")
    text = "\n".join(lines) + "\n" + table.getvalue()
    if isinstance(destination, (str, os.PathLike)):
        with open(destination, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    else:
        destination.write(text)
