"""Contact sheets: the character rendered before and after an edit, to look at, not to measure.

``contact_sheet`` renders the armature's skinned meshes with Workbench (it works headless on
the bpy module) at a few frames of each edit, the source above the result, each picture
captioned with its frame and instruction, and writes one PNG. A rig with no mesh gets a
temporary one for the render: an elongated octahedron per bone segment, skinned to it. Everything it
adds to the scene is removed again, and the scene's render settings are put back.
"""

from __future__ import annotations

import os
import tempfile
import textwrap
from contextlib import contextmanager
from pathlib import Path

import bpy
import numpy as np
from mathutils import Vector

from .read import deforming_meshes

SIZE = (320, 240)
PER_EDIT = 4


def _material(name: str, color) -> "bpy.types.Material":
    material = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    material.diffuse_color = color
    return material


def _bone_mesh(obj):
    """A mesh of one octahedron per bone segment, weighted fully to its bone, deformed by ``obj``."""
    verts, faces, groups = [], [], {}
    # Joint to joint (a parent's head to each child's head, skinned to the parent): BVH imports
    # aim a bone's tail at one child only, and twist bones overlap their parents.
    segments = [(b.parent, b.parent.head_local, b.head_local) for b in obj.data.bones if b.parent]
    segments += [(b, b.head_local, b.tail_local) for b in obj.data.bones if not b.children]
    for bone, head, tail in segments:
        head, tail = np.array(head), np.array(tail)
        length = np.linalg.norm(tail - head)
        if length < 1e-4:
            continue
        axis = (tail - head) / length
        side = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        side /= np.linalg.norm(side)
        other = np.cross(axis, side)
        ring = head + 0.2 * (tail - head)
        r = 0.16 * length
        base = len(verts)
        verts += [head, tail] + [ring + r * (c * side + s * other) for c, s in ((1, 0), (0, 1), (-1, 0), (0, -1))]
        for i in range(4):
            a, b = base + 2 + i, base + 2 + (i + 1) % 4
            faces += [(base, b, a), (base + 1, a, b)]
        groups.setdefault(bone.name, []).extend(range(base, base + 6))
    mesh = bpy.data.meshes.new("ReFit preview bones")
    mesh.from_pydata([list(map(float, v)) for v in verts], [], faces)
    mesh.materials.append(_material("ReFit preview bones", (0.25, 0.4, 0.6, 1.0)))
    body = bpy.data.objects.new("ReFit preview bones", mesh)
    bpy.context.scene.collection.objects.link(body)
    body.parent = obj
    for name, indices in groups.items():
        body.vertex_groups.new(name=name).add(indices, 1.0, 'REPLACE')
    body.modifiers.new("Armature", 'ARMATURE').object = obj
    return body


@contextmanager
def _render_setup(obj):
    """Workbench, a camera, a mesh to see; all put back or removed on exit."""
    scene = bpy.context.scene
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.camera, scene.frame_current, obj.animation_data.action)
    camera = bpy.data.objects.new("ReFit preview camera", bpy.data.cameras.new("ReFit preview camera"))
    scene.collection.objects.link(camera)
    stand_in = None if deforming_meshes(obj) else _bone_mesh(obj)
    try:
        render.engine = 'BLENDER_WORKBENCH'
        render.resolution_x, render.resolution_y = SIZE
        render.resolution_percentage = 100
        scene.display.shading.light = 'STUDIO'
        scene.display.shading.color_type = 'MATERIAL'
        scene.camera = camera
        yield camera
    finally:
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, scene.camera) = saved[:6]
        obj.animation_data.action = saved[7]
        scene.frame_set(saved[6])
        data = camera.data
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(data)
        for name in ("ReFit preview caption", "ReFit preview bones"):
            if name in bpy.data.materials:
                bpy.data.materials.remove(bpy.data.materials[name])
        if stand_in is not None:
            mesh = stand_in.data
            bpy.data.objects.remove(stand_in)
            bpy.data.meshes.remove(mesh)


def _height(obj) -> float:
    """The rig's rest height (bone heads and tails), in world units."""
    z = [p[2] for b in obj.data.bones for p in (b.head_local, b.tail_local)]
    return max((max(z) - min(z)) * max(obj.matrix_world.to_scale()), 0.3)


def _facing(obj, bones: tuple[str, str, str]) -> tuple[Vector, Vector]:
    """(pelvis position, the way the camera looks from) for the current frame: the
    character's front left. ``bones``: the pelvis and the left and right hip bones."""
    pose, world = obj.pose.bones, obj.matrix_world
    pelvis, left, right = (world @ pose[b].head for b in bones)
    across = left - right
    across.z = 0.0
    across = across.normalized() if across.length > 1e-6 else Vector((1.0, 0.0, 0.0))
    forward = across.cross(Vector((0.0, 0.0, 1.0)))
    return pelvis, (1.6 * forward + 1.1 * across + Vector((0.0, 0.0, 0.25))).normalized()


def _render(path: Path) -> np.ndarray:
    bpy.context.scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(str(path))
    try:
        pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(image.size[1], image.size[0], 4)
    finally:
        bpy.data.images.remove(image)


def _caption(camera, text: str):
    """A text object in front of ``camera``, at the top of its picture."""
    curve = bpy.data.curves.new("ReFit preview caption", 'FONT')
    curve.body = text
    curve.size = 0.014
    curve.align_x = 'CENTER'
    curve.materials.append(_material("ReFit preview caption", (0.02, 0.02, 0.02, 1.0)))
    label = bpy.data.objects.new("ReFit preview caption", curve)
    bpy.context.scene.collection.objects.link(label)
    label.parent = camera
    label.location = (0.0, 0.118, -0.5)
    return label


def _write_png(pixels: np.ndarray, path: Path) -> None:
    """Save (H, W, 4) float pixels (bottom row first, as Blender's) as a PNG, atomically."""
    height, width = pixels.shape[:2]
    image = bpy.data.images.new("ReFit contact sheet", width, height, alpha=True)
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        image.pixels.foreach_set(np.ascontiguousarray(pixels, dtype=np.float32).ravel())
        image.filepath_raw = tmp
        image.file_format = 'PNG'
        image.save()
        os.replace(tmp, path)
    finally:
        bpy.data.images.remove(image)
        if os.path.exists(tmp):
            os.remove(tmp)


def contact_sheet(obj, source, result, edits, path, *, per_edit: int = PER_EDIT, bones=None) -> Path:
    """Write a PNG at ``path``: ``source`` (top row) and ``result`` (bottom row) actions of
    ``obj`` at ``per_edit`` frames spread over each edit (first, last, text).

    ``bones``: (pelvis, left hip, right hip) bone names to aim the camera by; default: the
    rig map's."""
    path = Path(path)
    if bones is None:
        from ..core.rigmaps import detect_rig_map

        mapped = detect_rig_map([b.name for b in obj.pose.bones]).bones
        bones = (mapped["pelvis"], mapped["left_hip"], mapped["right_hip"])
    columns = [(text, first, last, int(f)) for first, last, text in edits
               for f in np.linspace(first, last, per_edit + 2)[1:-1].round()]
    scene = bpy.context.scene
    rows = []
    with tempfile.TemporaryDirectory() as tmp, _render_setup(obj) as camera:
        height = _height(obj)
        distance = 2.8 * height
        views = []
        obj.animation_data.action = source
        for _, _, _, frame in columns:
            scene.frame_set(frame)
            views.append(_facing(obj, bones)[1])
        for label, action in (("source", source), ("ReFit", result)):
            obj.animation_data.action = action
            row = []
            for (text, first, last, frame), direction in zip(columns, views):
                scene.frame_set(frame)
                aim = _facing(obj, bones)[0] - Vector((0.0, 0.0, 0.08 * height))   # each row on its own character
                camera.location = aim + distance * direction
                camera.rotation_euler = (-direction).to_track_quat('-Z', 'Y').to_euler()
                caption = _caption(camera, f"{label}, frame {frame}\n" + textwrap.fill(f"{first}-{last}: {text}", 48))
                try:
                    row.append(_render(Path(tmp) / f"{label}_{frame}.png"))
                finally:
                    data = caption.data
                    bpy.data.objects.remove(caption)
                    bpy.data.curves.remove(data)
            rows.append(np.concatenate(row, axis=1))
    # Blender's pixels run bottom row first: the result row goes first to end up below.
    _write_png(np.concatenate(rows[::-1], axis=0), path)
    return path
