"""The demo character (blender/character.py) and the README's main job (scripts/demo.py), on the bpy module."""

from __future__ import annotations

import subprocess
import sys
import time
from importlib import import_module

import numpy as np
import pytest

from helpers import ROOT, ROTATION_MODES, world_keypoints

EDITOR_WEIGHTS = ROOT / "refit_addon" / "weights" / "refit_editor.safetensors"


@pytest.fixture(autouse=True)
def _empty_file():
    import bpy

    bpy.ops.wm.read_homefile(use_empty=True)
    yield
    bpy.ops.wm.read_homefile(use_empty=True)


@pytest.fixture
def character(refit):
    return import_module(refit.package.__name__ + ".blender.character")


def _weights(body) -> np.ndarray:
    """(V, groups) vertex group weights of a mesh object."""
    out = np.zeros((len(body.data.vertices), len(body.vertex_groups)))
    for v in body.data.vertices:
        for g in v.groups:
            out[v.index, g.group] = g.weight
    return out


def test_character_builds(refit, character):
    import bpy

    obj = character.build_refit_character()
    skel = refit.skeleton.refit_body()
    assert sorted(b.name for b in obj.data.bones) == sorted(refit.skeleton.REFIT_BONE_NAMES)
    _, joints = skel.rest_pose()
    heads = np.array([obj.data.bones[name].head_local for name in skel.names])
    np.testing.assert_allclose(heads, joints, atol=1e-6)
    parents = [obj.data.bones[name].parent for name in skel.names]
    assert [p.name if p else None for p in parents] == [skel.names[p] if p >= 0 else None for p in skel.parents]
    assert {pb.rotation_mode for pb in obj.pose.bones} == {'QUATERNION'}
    # Predictable axes: Z forward on the spine and legs, up on the arms.
    z_axis = {b.name: np.array(b.matrix_local)[:3, 2] for b in obj.data.bones}
    for names, direction in ((("Spine1", "Neck", "L_Hip", "R_Knee"), (0, -1, 0)),
                             (("L_Shoulder", "R_Elbow", "L_Foot"), (0, 0, 1))):
        for name in names:
            assert z_axis[name] @ direction > 0.95, (name, z_axis[name])

    (body,) = obj.children
    assert body.type == 'MESH' and 1000 < len(body.data.vertices) < 8000
    (modifier,) = body.modifiers
    assert modifier.type == 'ARMATURE' and modifier.object == obj
    assert sorted(g.name for g in body.vertex_groups) == sorted(skel.names)
    weights = _weights(body)
    np.testing.assert_allclose(weights.sum(1), 1.0, atol=1e-5)
    assert (weights > 0).sum(1).max() > 1, "joints should blend neighbouring bones"
    assert len(body.data.materials) >= 3
    assert bpy.context.view_layer.objects.active == obj


def test_the_body_follows_the_bones(refit, character):
    """A vertex skinned to one bone alone moves rigidly with it: pose @ inverse(rest) @ vertex."""
    import bpy

    obj = character.build_refit_character()
    character.apply_walk(obj, 20)
    (body,) = obj.children
    weights = _weights(body)
    rest = np.array([v.co for v in body.data.vertices])
    bpy.context.scene.frame_set(12)
    evaluated = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
    posed = np.array([v.co for v in evaluated.data.vertices])
    assert np.abs(posed - rest).max() > 0.1
    for name in ("R_Wrist", "L_Knee", "Head"):
        j = body.vertex_groups[name].index
        rigid = np.flatnonzero(weights[:, j] == 1.0)
        assert len(rigid) > 20, name
        bone = obj.pose.bones[name]
        skin = np.array(bone.matrix) @ np.linalg.inv(np.array(bone.bone.matrix_local))
        expected = rest[rigid] @ skin[:3, :3].T + skin[:3, 3]
        np.testing.assert_allclose(posed[rigid], expected, atol=1e-4, err_msg=name)


@pytest.mark.parametrize("modes", ["quaternion", "mixed"])
def test_apply_walk_matches_the_procedural_walk(refit, character, modes):
    """Keyed in each bone's frame (any rotation mode), the walk reads back as core.procedural's keypoints."""
    import bpy

    walk_keypoints = import_module(refit.package.__name__ + ".core.procedural").walk_keypoints
    obj = character.build_refit_character(with_mesh=False)
    if modes == "mixed":
        for pb in obj.pose.bones:
            pb.rotation_mode = ROTATION_MODES.get(pb.name, 'QUATERNION')
    action = character.apply_walk(obj, 45, fps=30, start_frame=5, name="stroll")
    scene = bpy.context.scene
    assert obj.animation_data.action == action and action.name == "stroll"
    assert (scene.render.fps, scene.frame_start, scene.frame_end) == (30, 5, 49)
    slot = refit.compat.slot_identifier(obj)
    assert {len(fc.keyframe_points) for fc in refit.compat.fcurves(action, slot)} == {45}
    got = character.read_keypoints(obj)
    err_mm = np.linalg.norm(got - walk_keypoints(45, 30.0), axis=-1) * 1000
    assert err_mm.max() < 1.0, err_mm.max()
    np.testing.assert_allclose(world_keypoints(refit, obj, action), got, atol=1e-9)


def test_rig_map_detects_the_refit_body(refit, character):
    obj = character.build_refit_character(with_mesh=False)
    rig_map = refit.api.detect_rig(obj)
    assert rig_map.scheme == "ReFit body"
    assert sorted(rig_map.bones.values()) == sorted(b.name for b in obj.data.bones)


def test_demo_runs_end_to_end(refit, tmp_path):
    """scripts/demo.py --frames 40, headless: edits if the editing model is trained, else a re-fit."""
    import bpy
    import matplotlib.image

    trained = EDITOR_WEIGHTS.exists()
    start = time.perf_counter()
    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo.py"), "--frames", "40", "--sampler", "ddim",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=180, cwd=ROOT)
    seconds = time.perf_counter() - start
    print(f"\ndemo --frames 40 took {seconds:.1f} s:\n{run.stdout}")
    assert run.returncode == 0, run.stderr
    if trained:
        assert "not trained yet" not in run.stdout
        assert "edit       5-18 'raise the right hand higher'" in run.stdout
        assert "edit       19-40 'walk in a masculine way'" in run.stdout
        assert "parts      'raise the right hand higher' moved the right arm; the rest kept its pose" in run.stdout
        assert "'walk in a masculine way' moved" not in run.stdout      # the whole body: nothing to say
        assert "read       'walk in a masculine way': style edit of the whole body, read as the masculine style" \
            in run.stdout
    else:
        assert ("the editing model is not trained yet (refit_addon/weights/refit_editor.safetensors missing): "
                "re-fitting the walk without edits") in run.stdout
        assert "none applied (re-fit)" in run.stdout

    image = matplotlib.image.imread(tmp_path / "refit_demo.png")
    assert image.shape[0] > 600 and image.shape[1] > 900
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "refit_demo.blend"))
    obj = bpy.data.objects["ReFit"]
    assert obj.animation_data.action.name == "walk.refit"
    assert {"walk", "walk.refit"} <= set(bpy.data.actions.keys())
    assert [c.type for c in obj.children] == ['MESH']
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (1, 40, 30)
    # The saved result moves only inside the edits (frames 5-40), and there it follows the model.
    source, result = bpy.data.actions["walk"], obj.animation_data.action
    change = np.linalg.norm(world_keypoints(refit, obj, result) - world_keypoints(refit, obj, source), axis=-1)
    change = change.max(-1)                                           # (40,) metres, frames 1-40
    if trained:
        assert change[0:4].max() < 1e-5 and change[4:40].min() > 1e-4 and change[4:40].max() > 0.01
    else:
        assert change.max() < 0.02
