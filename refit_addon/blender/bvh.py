"""BVH out in the convention BVH in had: Y up, the input's joints, channels, end sites and frame time.

Blender's importer turns a BVH's Y-up skeleton into Blender's Z up (it applies the axis
conversion to the armature), and its exporter writes the armature as it is: Z up, so a
character imported again lies on its back. ``export_bvh`` writes a copy of the armature with
the conversion undone, through Blender's own exporter, then gives the file the input's header
(the importer lengthens zero-length end bones, the exporter rounds the frame time to six
digits) and channel layout (the exporter writes six channels for every joint). With no
edit, a round trip gives the input back within rounding (``blender_tests/test_bvh.py``).
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import axis_conversion

#: What Blender's BVH importer assumes by default (and the batch script imports with).
IMPORT_AXES = {"from_forward": "-Z", "from_up": "Y"}



def export_bvh(obj, action, path: str | Path, *, scale: float, frames: tuple[int, int],
               like: str | Path | None = None) -> None:
    """Write ``action`` on armature ``obj`` to ``path`` Y up, ``scale`` file units per metre;
    ``like``: the BVH it was imported from, whose end sites and frame time the file keeps."""
    view_layer = bpy.context.view_layer
    active, selected = view_layer.objects.active, [o for o in view_layer.objects if o.select_get()]
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.animation_data.action = action
    bpy.context.scene.collection.objects.link(copy)
    try:
        bpy.ops.object.select_all(action='DESELECT')
        copy.select_set(True)
        view_layer.objects.active = copy
        copy.matrix_world = axis_conversion(**IMPORT_AXES).to_4x4().inverted() @ copy.matrix_world
        bpy.ops.object.transform_apply(location=False, rotation=True, scale=False)
        bpy.ops.export_anim.bvh(filepath=str(path), global_scale=scale, frame_start=frames[0], frame_end=frames[1],
                                rotate_mode='NATIVE', root_transform_only=False)
    finally:
        data = copy.data
        bpy.data.objects.remove(copy)
        bpy.data.armatures.remove(data)
        for o in selected:
            o.select_set(True)
        view_layer.objects.active = active
    if like is not None:
        _keep_input_details(Path(path), Path(like))


def _keep_input_details(path: Path, source: Path) -> None:
    """Give the exported file the input's header (its hierarchy text, with End Site offsets the
    importer lengthened, and its Frame Time when the frame counts match) and its channel
    layout: Blender writes six channels for every joint; a joint the input gave rotations
    only keeps rotations only. Left as exported if the joints differ."""
    text, original = path.read_text(), source.read_text(errors="replace")
    joints, channels = _layout(text)
    in_joints, in_channels = _layout(original)
    if joints != in_joints or any(not set(b) <= set(a) for a, b in zip(channels, in_channels)):
        return
    columns, start = [], 0
    for have, want in zip(channels, in_channels):
        columns += [start + have.index(c) for c in want]
        start += len(have)
    head, _, motion = text.partition("MOTION")
    in_head, _, in_motion = original.partition("MOTION")
    lines = motion.strip().splitlines()
    in_lines = in_motion.strip().splitlines()
    header = lines[:2] if lines[0].split()[-1] != in_lines[0].split()[-1] else [ln.rstrip() for ln in in_lines[:2]]
    rows = [" ".join(ln.split()[i] for i in columns) for ln in lines[2:] if ln.strip()]
    path.write_text(in_head.rstrip() + "\nMOTION\n" + "\n".join(header + rows) + "\n")


def _layout(text: str) -> tuple[list[str], list[list[str]]]:
    """Joint names (ROOT and JOINT, in order) and each one's channel names."""
    joints, channels = [], []
    for line in text.partition("MOTION")[0].splitlines():
        words = line.split()
        if words and words[0] in ("ROOT", "JOINT"):
            joints.append(words[1])
        elif words and words[0] == "CHANNELS":
            channels.append(words[2:])
    return joints, channels
