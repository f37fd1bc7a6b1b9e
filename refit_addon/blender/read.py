"""Read an armature's motion: evaluate the scene frame by frame and collect bone matrices.

One pass over the frames fills plain arrays (``ArmatureMotion``); everything downstream
(keypoints, pose fit, writing keys) works on those arrays alone. The pass is fast because:

- pose bone matrices and channel values come out with ``foreach_get`` (one call per frame
  and property, no Python loop over bones);
- meshes deformed by the armature are disabled in viewports while sampling, so
  ``frame_set`` does not skin them (or run their other modifiers) every frame: with a 32k
  vertex skinned, subdivided mesh, 6 ms a frame becomes 0.1 ms.

The scene's current frame, the object's assigned action and every visibility flag are put
back as they were, whatever happens.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import bpy
import numpy as np

from . import compat

#: Pose bone channels sampled every frame (property, width). Their values at unedited
#: frames continue the written curves, so quaternion signs and Euler turns stay continuous.
CHANNELS = (("location", 3), ("rotation_quaternion", 4), ("rotation_axis_angle", 4),
            ("rotation_euler", 3), ("scale", 3))


@dataclass
class ArmatureMotion:
    """An armature's motion over integer frames, every bone, as the scene evaluated it."""

    object_name: str
    bone_names: tuple[str, ...]       # pose.bones order
    parents: np.ndarray               # (B,) index of each bone's parent, -1 for roots
    connected: np.ndarray             # (B,) bool, bone.use_connect (its location is ignored)
    frames: np.ndarray                # (T,) scene frame numbers
    object_matrices: np.ndarray       # (T, 4, 4) obj.matrix_world
    pose_matrices: np.ndarray         # (T, B, 4, 4) pose_bone.matrix (armature space)
    rest_matrices: np.ndarray         # (B, 4, 4) bone.matrix_local (armature space)
    channels: dict[str, np.ndarray]   # name -> (T, B, width) pose bone channel values

    @property
    def world_matrices(self) -> np.ndarray:
        """(T, B, 4, 4) obj.matrix_world @ pose_bone.matrix."""
        return self.object_matrices[:, None] @ self.pose_matrices

    def world_rotations(self) -> np.ndarray:
        """(T, B, 3, 3) world orientation of each bone, scale removed."""
        return _normalized(self.world_matrices[..., :3, :3])

    def world_heads(self) -> np.ndarray:
        """(T, B, 3) world position of each bone's head."""
        return self.world_matrices[..., :3, 3]

    def rest_world(self) -> tuple[np.ndarray, np.ndarray]:
        """World rest orientations (B, 3, 3) and heads (B, 3), placed by the first frame's object matrix."""
        rest = self.object_matrices[0] @ self.rest_matrices
        return _normalized(rest[:, :3, :3]), rest[:, :3, 3]


def _normalized(m: np.ndarray) -> np.ndarray:
    """Columns scaled to unit length: a bone matrix without its (uniform) scale."""
    return m / np.linalg.norm(m, axis=-2, keepdims=True).clip(1e-12)


def deforming_meshes(obj) -> list:
    """Objects deformed by ``obj`` through an Armature modifier that none of its bones depend on."""
    targets = {getattr(c, "target", None) for pb in obj.pose.bones for c in pb.constraints}
    return [other for other in bpy.data.objects if other not in targets and any(
        mod.type == 'ARMATURE' and mod.object == obj for mod in getattr(other, "modifiers", ()))]


@contextlib.contextmanager
def sampling_state(obj, scene, action=None):
    """Leave ``obj``'s skinned meshes out of evaluation, optionally assign ``action``; restore all on exit."""
    frame, subframe = scene.frame_current, scene.frame_subframe
    meshes = [(mesh, mesh.hide_viewport) for mesh in deforming_meshes(obj)]
    anim = obj.animation_data
    previous = (anim.action, compat.slot_identifier(obj)) if anim else None
    try:
        for mesh, _ in meshes:
            mesh.hide_viewport = True  # disabled in viewports: not evaluated at all
        if action is not None and (anim is None or anim.action != action):
            compat.assign_action(obj, action, previous[1] if previous else None)
        yield
    finally:
        if action is not None and previous is not None and obj.animation_data.action != previous[0]:
            compat.assign_action(obj, previous[0], previous[1])
        for mesh, hidden in meshes:
            mesh.hide_viewport = hidden
        scene.frame_set(frame, subframe=subframe)


def sample_motion(obj, frames, *, scene=None, action=None) -> ArmatureMotion:
    """Evaluate ``obj`` at each of ``frames`` (scene frame numbers) and collect its bones.

    ``action``: sample this action instead of the assigned one (assigned only while sampling).
    """
    if obj is None or obj.type != 'ARMATURE':
        raise ValueError("select an armature")
    scene = scene or bpy.context.scene
    frames = np.asarray(frames, dtype=np.int64)
    bones = obj.pose.bones
    names = tuple(b.name for b in bones)
    n, t = len(names), len(frames)
    index = {name: i for i, name in enumerate(names)}
    parents = np.array([index[b.parent.name] if b.parent else -1 for b in bones], dtype=np.int64)

    rest = np.array([np.array(b.bone.matrix_local) for b in bones], dtype=np.float64)
    connected = np.array([b.bone.use_connect for b in bones], dtype=bool)
    pose = np.empty((t, n * 16), dtype=np.float32)
    objm = np.empty((t, 4, 4))
    channels = {name: np.empty((t, n * width), dtype=np.float32) for name, width in CHANNELS}
    with sampling_state(obj, scene, action):
        for i, f in enumerate(frames):
            scene.frame_set(int(f))
            bones.foreach_get("matrix", pose[i])
            for name, buf in channels.items():
                bones.foreach_get(name, buf[i])
            objm[i] = np.array(obj.matrix_world)
    # foreach_get hands matrices out column by column: transpose to row-major.
    pose = pose.reshape(t, n, 4, 4).swapaxes(-1, -2).astype(np.float64)
    channels = {name: buf.reshape(t, n, width).astype(np.float64)
                for (name, width), buf in zip(CHANNELS, channels.values())}
    return ArmatureMotion(obj.name, names, parents, connected, frames, objm, pose, rest, channels)
