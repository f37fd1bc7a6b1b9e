"""The demo character: the ReFit body as a Blender armature with a simple skinned body, and its walk.

The armature is ``core.skeleton.refit_body()`` bone for bone (same names, heads at its joints),
so the rig map detects it as "ReFit body" and the core's procedural walk plays on it as is.
Bone axes are predictable: Y runs along the bone (head to tail); Z points forward (-Y) on the
spine, neck, head and legs, and up (+Z) on the collars, arms, hands and feet.

The body is made with trimesh from tapered capsules and ellipsoids, one part per bone,
concatenated (no boolean union needed), about 4,400 vertices. Each vertex is skinned
to the bone of its part and that bone's neighbours, by distance to their segments.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core import keypoints as kp
from ..core.procedural import walk
from ..core.rigmaps import KeypointRig, detect_rig_map
from ..core.skeleton import refit_body, refit_rest_keypoints
from . import compat
from .read import sample_motion
from .write import channel_values

#: Leaf bones' tails, and the torso bones whose tail is not their first child.
_HEAD_TAIL = np.array([0.0, 0.0, 0.16])    # head joint to the top of the head
_TOE_TAIL = np.array([0.0, -0.07, 0.0])    # toe base to the toe tips
_TORSO_TAILS = {"Pelvis": "Spine1", "Spine3": "Neck"}

#: Skinning: a vertex takes a neighbour bone's weight by exp(-(extra distance) / falloff).
SKIN_FALLOFF = 0.015
SKIN_MIN_WEIGHT = 0.01

#: Material name -> base colour (linear RGB).
MATERIALS = {
    "ReFit Skin": (0.80, 0.56, 0.42),
    "ReFit Shirt": (0.12, 0.30, 0.55),
    "ReFit Trousers": (0.16, 0.16, 0.19),
    "ReFit Shoes": (0.35, 0.20, 0.10),
    "ReFit Eyes": (0.02, 0.02, 0.02),
}


def bone_tails(skeleton, rest_positions: np.ndarray) -> np.ndarray:
    """(J, 3) rest tail of each bone: its child's joint, or a sensible end for leaf bones."""
    names = skeleton.names
    keypoints = refit_rest_keypoints()
    tails = np.empty_like(rest_positions)
    for j, name in enumerate(names):
        children = [c for c, p in enumerate(skeleton.parents) if p == j]
        side = "left" if name.startswith("L_") else "right"
        if name in _TORSO_TAILS:
            tails[j] = rest_positions[names.index(_TORSO_TAILS[name])]
        elif children:
            tails[j] = rest_positions[children[0]]
        elif name == "Head":
            tails[j] = rest_positions[j] + _HEAD_TAIL
        elif name.endswith("Wrist"):  # the knuckles, between index1 and ring1
            tails[j] = keypoints[[kp.KEYPOINT_INDEX[f"{side}_index1"], kp.KEYPOINT_INDEX[f"{side}_ring1"]]].mean(0)
        else:  # feet
            tails[j] = rest_positions[j] + _TOE_TAIL
    return tails


def build_refit_character(name: str = "ReFit", *, with_mesh: bool = True):
    """The ReFit body as an armature object in the scene, active, with a skinned body mesh child.

    Pose bones use QUATERNION rotation. Returns the armature object.
    """
    skel = refit_body()
    _, heads = skel.rest_pose()
    tails = bone_tails(skel, heads)
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    edit_bones = []
    for j, bone_name in enumerate(skel.names):
        eb = arm.edit_bones.new(bone_name)
        eb.head, eb.tail = heads[j], tails[j]
        direction = tails[j] - heads[j]
        vertical = abs(direction[2]) > np.abs(direction[:2]).max()
        eb.align_roll((0.0, -1.0, 0.0) if vertical else (0.0, 0.0, 1.0))
        parent = skel.parents[j]
        if parent >= 0:
            eb.parent = edit_bones[parent]
            eb.use_connect = bool(np.allclose(tails[parent], heads[j]))
        edit_bones.append(eb)
    bpy.ops.object.mode_set(mode='OBJECT')
    for pb in obj.pose.bones:
        pb.rotation_mode = 'QUATERNION'
    if with_mesh:
        _add_body(obj, skel, heads, tails)
    return obj


# ---------------------------------------------------------------------------------------------
# The body mesh


def _aligned(mesh, start: np.ndarray, end: np.ndarray):
    """``mesh`` (built along +Z from the origin) turned and moved to run from start to end."""
    import trimesh

    transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], end - start)
    transform[:3, 3] = start
    return mesh.apply_transform(transform)


def _limb(start: np.ndarray, end: np.ndarray, radii, *, depth: float = 1.0, cap: float = 1.0,
          sections: int = 16):
    """A capsule from start to end whose radius follows ``radii`` (evenly spaced along it).

    ``depth`` squashes the cross-section front to back (an ellipse); ``cap`` the end domes.
    """
    import trimesh

    length = float(np.linalg.norm(end - start))
    radii = np.asarray(radii, dtype=np.float64)
    dome = np.linspace(0.0, np.pi / 2, 5)[1:-1]
    z = np.linspace(0.0, length, max(len(radii), 2) * 2)
    r = np.interp(z, np.linspace(0.0, length, len(radii)), radii)
    profile = np.concatenate([
        [[0.0, -radii[0] * cap]],
        np.c_[radii[0] * np.sin(dome), -radii[0] * cap * np.cos(dome)],
        np.c_[r, z],
        np.c_[radii[-1] * np.cos(dome), length + radii[-1] * cap * np.sin(dome)],
        [[0.0, length + radii[-1] * cap]],
    ])
    mesh = trimesh.creation.revolve(profile, sections=sections)
    mesh.vertices = mesh.vertices * (1.0, depth, 1.0)
    return _aligned(mesh, start, end)


def _ellipsoid(center, radii, subdivisions: int = 3):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    mesh.vertices = mesh.vertices * np.asarray(radii) + np.asarray(center)
    return mesh


def body_parts(skeleton, heads: np.ndarray, tails: np.ndarray) -> list[tuple[str, str, object]]:
    """(bone, material, trimesh) for every part of the body, in the rest (T-) pose."""
    p = {n: heads[j] for j, n in enumerate(skeleton.names)}
    tail = {n: tails[j] for j, n in enumerate(skeleton.names)}
    keypoints = refit_rest_keypoints()
    waist, chest_top = np.array([0.0, 0.01, 1.02]), np.array([0.0, 0.015, 1.40])
    parts = [
        ("Pelvis", "ReFit Trousers", _ellipsoid((0.0, 0.005, 0.925), (0.165, 0.115, 0.105))),
        # One torso for the three spine bones: waist, belly, chest, shoulders (skinned by distance).
        ("Spine2", "ReFit Shirt", _limb(waist, chest_top, (0.145, 0.14, 0.15, 0.17, 0.175, 0.165),
                                        depth=0.7, cap=0.35, sections=24)),
        ("Neck", "ReFit Skin", _limb(p["Neck"] - (0, 0, 0.03), p["Head"], (0.05, 0.046))),
        ("Head", "ReFit Skin", _ellipsoid(p["Head"] + (0.0, -0.01, 0.07), (0.085, 0.10, 0.11))),
    ]
    for side, sign, s in (("L", 1.0, "left"), ("R", -1.0, "right")):
        eye = keypoints[kp.KEYPOINT_INDEX[f"{s}_eye"]] + (0.0, -0.02, 0.0)
        hand = (p[f"{side}_Wrist"] + tail[f"{side}_Wrist"]) / 2 + (sign * 0.01, 0.0, 0.0)
        parts += [
            ("Head", "ReFit Eyes", _ellipsoid(eye, (0.014, 0.008, 0.014), subdivisions=1)),
            (f"{side}_Collar", "ReFit Shirt", _limb(p[f"{side}_Collar"], p[f"{side}_Shoulder"], (0.055, 0.05))),
            (f"{side}_Shoulder", "ReFit Shirt", _limb(p[f"{side}_Shoulder"], p[f"{side}_Elbow"], (0.05, 0.04))),
            (f"{side}_Elbow", "ReFit Skin", _limb(p[f"{side}_Elbow"], p[f"{side}_Wrist"], (0.038, 0.03))),
            (f"{side}_Wrist", "ReFit Skin", _ellipsoid(hand, (0.065, 0.045, 0.02), subdivisions=2)),
            (f"{side}_Hip", "ReFit Trousers", _limb(p[f"{side}_Hip"], p[f"{side}_Knee"], (0.075, 0.068, 0.055))),
            (f"{side}_Knee", "ReFit Trousers", _limb(p[f"{side}_Knee"], p[f"{side}_Ankle"], (0.053, 0.05, 0.04))),
            (f"{side}_Ankle", "ReFit Shoes",
             _ellipsoid((sign * 0.11, -0.045, 0.04), (0.048, 0.125, 0.04), subdivisions=2)),
        ]
    return parts


def _segment_distances(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """(V, B) distance from each point to each bone segment head-tail."""
    axis = tails - heads                                               # (B, 3)
    rel = points[:, None] - heads[None]                                # (V, B, 3)
    t = np.clip((rel * axis).sum(-1) / (axis * axis).sum(-1), 0.0, 1.0)
    return np.linalg.norm(rel - t[..., None] * axis, axis=-1)


def skin_weights(points: np.ndarray, owner: np.ndarray, skeleton, heads: np.ndarray,
                 tails: np.ndarray) -> np.ndarray:
    """(V, B) skin weights, rows summing to 1.

    A vertex of the part of bone ``owner[v]`` may take weight from that bone, its parent and its
    children only (never the other leg across the crotch): by how much farther each of their
    segments is than the nearest one, so joints blend smoothly and mid-segment stays rigid.
    """
    n_bones = len(skeleton)
    allowed = np.eye(n_bones, dtype=bool)
    for j, parent in enumerate(skeleton.parents):
        if parent >= 0:
            allowed[j, parent] = allowed[parent, j] = True
    dist = np.where(allowed[owner], _segment_distances(points, heads, tails), np.inf)
    weights = np.exp(-(dist - dist.min(1, keepdims=True)) / SKIN_FALLOFF)
    weights[weights < SKIN_MIN_WEIGHT] = 0.0
    return weights / weights.sum(1, keepdims=True)


def _material(name: str, color) -> "bpy.types.Material":
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.diffuse_color = (*color, 1.0)                                  # solid viewport colour
    if not mat.use_nodes:  # always on (and deprecated) in 5.0
        mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.6
    return mat


def _add_body(obj, skeleton, heads: np.ndarray, tails: np.ndarray):
    """Build the body mesh, skin it to ``obj`` (Armature modifier + vertex groups), parent it."""
    parts = body_parts(skeleton, heads, tails)
    materials = list(MATERIALS)
    vertices, faces, owner, face_material = [], [], [], []
    offset = 0
    for bone, material, part in parts:
        vertices.append(part.vertices)
        faces.append(part.faces + offset)
        owner.append(np.full(len(part.vertices), skeleton.index(bone)))
        face_material.append(np.full(len(part.faces), materials.index(material)))
        offset += len(part.vertices)
    vertices, faces = np.concatenate(vertices), np.concatenate(faces)
    owner, face_material = np.concatenate(owner), np.concatenate(face_material)

    mesh = bpy.data.meshes.new(obj.name + "Body")
    mesh.from_pydata(vertices.tolist(), [], faces.tolist())
    for name in materials:
        mesh.materials.append(_material(name, MATERIALS[name]))
    mesh.polygons.foreach_set("material_index", face_material.astype(np.int32))
    mesh.shade_smooth()
    mesh.update()
    body = bpy.data.objects.new(obj.name + "Body", mesh)
    bpy.context.scene.collection.objects.link(body)
    body.parent = obj

    weights = skin_weights(vertices, owner, skeleton, heads, tails)
    for j, bone in enumerate(skeleton.names):
        group = body.vertex_groups.new(name=bone)
        for v in np.flatnonzero(weights[:, j]):
            group.add([int(v)], float(weights[v, j]), 'REPLACE')
    modifier = body.modifiers.new("Armature", 'ARMATURE')
    modifier.object = obj


# ---------------------------------------------------------------------------------------------
# Motion


def key_pose(obj, rotations: dict[str, np.ndarray], locations: dict[str, np.ndarray] | None = None, *,
             start_frame: int = 1, name: str = "pose"):
    """Key per-frame basis rotations (bone -> (T, 3, 3)) and locations (bone -> (T, 3)) as a new action, assigned.

    Each bone is keyed in its own rotation_mode (quaternions sign-continuous, Euler angles
    continuous), on every frame from ``start_frame``, in bulk.
    """
    action = compat.new_object_action(obj, name)
    slot = compat.slot_identifier(obj)
    n_frames = len(next(iter(rotations.values())))
    frames = start_frame + np.arange(n_frames, dtype=np.float64)
    identity = {"rotation_quaternion": np.tile([1.0, 0, 0, 0], (n_frames, 1)),
                "rotation_axis_angle": np.tile([0.0, 0, 1, 0], (n_frames, 1)),
                "rotation_euler": np.zeros((n_frames, 3))}
    keep = np.zeros(n_frames, dtype=bool)
    for bone, rotation in rotations.items():
        pb = obj.pose.bones[bone]
        curves = [channel_values(pb.rotation_mode, rotation, identity, keep)]
        if locations and bone in locations:
            curves.append(("location", locations[bone]))
        for prop, values in curves:
            for i in range(values.shape[1]):
                fcurve = compat.new_fcurve(action, slot, pb.path_from_id(prop), i, bone)
                fcurve.keyframe_points.add(n_frames)
                co = np.stack([frames, values[:, i]], -1).astype(np.float32)
                fcurve.keyframe_points.foreach_set("co", co.ravel())
                fcurve.update()
    return action


def apply_walk(obj, n_frames: int, fps: int = 30, start_frame: int = 1, name: str = "walk"):
    """Key ``core.procedural.walk`` on ``obj`` (a ReFit character) as a new action; set the scene's fps and range.

    The walk's local rotations act in world-aligned rest frames; a Blender bone's basis acts in
    its own rest frame R (bone.matrix_local's rotation, armature space), so basis = R^T @ local @ R,
    and the root's location is R^T @ (pelvis position - rest head).
    """
    skel = refit_body()
    local, root = walk(n_frames, fps)
    rotations, locations = {}, {}
    for j, bone in enumerate(skel.names):
        rest = np.array(obj.data.bones[bone].matrix_local)[:3, :3]
        rotations[bone] = rest.T @ local[:, j] @ rest
        if skel.parents[j] < 0:
            locations[bone] = (root - np.array(obj.data.bones[bone].head_local)) @ rest
    action = key_pose(obj, rotations, locations, start_frame=start_frame, name=name)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(fps), 1.0
    scene.frame_start, scene.frame_end = start_frame, start_frame + n_frames - 1
    return action


def read_keypoints(obj, action=None, frames=None) -> np.ndarray:
    """(T, 28, 3) world keypoints of ``action`` (default: the assigned one) through ``obj``'s rig map.

    ``frames``: scene frames to sample (default: the action's frame range).
    """
    action = action or obj.animation_data.action
    if frames is None:
        start, end = action.frame_range
        frames = np.arange(int(round(start)), int(round(end)) + 1)
    motion = sample_motion(obj, frames, action=action)
    rest_rot, rest_pos = motion.rest_world()
    rig = KeypointRig.from_rest(detect_rig_map(motion.bone_names), motion.bone_names, rest_rot, rest_pos)
    return rig.keypoints_from_world(motion.world_rotations(), motion.world_heads(), motion.bone_names)
