"""The scripting API on real armatures: re-fit accuracy, what is written, what is kept, bad input."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import build_refit_armature, fcurve_table, import_bvh, world_keypoints

RIGHT_ARM = ("right_elbow", "right_wrist", "right_index1", "right_ring1")


def _snapshot(obj):
    import bpy

    return sorted(bpy.data.actions.keys()), obj.animation_data.action if obj and obj.animation_data else None


class StandInEngine:
    """Test double for core.engine: swings the right arm up about the shoulder inside each edit."""

    def __init__(self, refit, angle: float = 0.35):
        from importlib import import_module

        self.kp = import_module(refit.package.__name__ + ".core.keypoints")
        self.angle = angle
        self.calls = []

    def edit_keypoints(self, joints, fps, edits, *, seed=0, sampler="ddpm", guidance=3.0):
        self.calls.append(dict(shape=joints.shape, dtype=joints.dtype, fps=fps, edits=list(edits),
                               seed=seed, sampler=sampler, guidance=guidance))
        out = joints.copy()
        c, s = np.cos(self.angle), np.sin(self.angle)
        turn = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]], dtype=np.float32)  # about +Y: -X arm goes up
        idx = [self.kp.KEYPOINT_INDEX[n] for n in RIGHT_ARM]
        pivot = self.kp.KEYPOINT_INDEX["right_shoulder"]
        for first, last, _text in edits:
            span = slice(first, last + 1)
            rel = joints[span][:, idx] - joints[span][:, pivot:pivot + 1]
            out[span, idx] = joints[span][:, pivot:pivot + 1] + rel @ turn.T
        return out


@pytest.fixture
def stand_in_engine(refit, monkeypatch):
    engine = StandInEngine(refit)
    monkeypatch.setitem(sys.modules, refit.package.__name__ + ".core.engine", engine)
    return engine


def test_refit_reproduces_the_source(refit, walking_rig):
    obj = walking_rig
    source = obj.animation_data.action
    before = fcurve_table(refit, source, refit.compat.slot_identifier(obj))
    result = refit.api.edit_action(obj, [])
    assert result.action.name == "walk.refit" and obj.animation_data.action == result.action
    assert result.source == source and result.frame_range == (1, 48)
    # The written keys reproduce the source's keypoints: re-read them through Blender.
    err_cm = np.linalg.norm(world_keypoints(refit, obj, result.action) - world_keypoints(refit, obj, source),
                            axis=-1) * 100
    print(f"\nReFit body re-fit: mean {err_cm.mean():.2f} cm, max {err_cm.max():.2f} cm, "
          f"timings {result.timings}")
    assert err_cm.mean() < 2.0 and err_cm.max() < 8.0
    assert abs(err_cm.mean() - result.fit_error_cm) < 0.05  # the writer is exact: error is the fit's alone
    # The source is untouched, and every F-curve is still there in the result.
    assert fcurve_table(refit, source, refit.compat.slot_identifier(obj)).keys() == before.keys()
    for key, co in fcurve_table(refit, source, refit.compat.slot_identifier(obj)).items():
        np.testing.assert_array_equal(co, before[key])
    assert fcurve_table(refit, result.action, refit.compat.slot_identifier(obj)).keys() == before.keys()
    # Numbered names, one suffix only when a result is refined.
    again = refit.api.edit_action(obj, [], action=result.action, frame_range=(1, 12))
    assert again.action.name == "walk.refit.001"


def test_bandai_bvh_refit(refit, bandai_bvh):
    obj = import_bvh(bandai_bvh)
    source = obj.animation_data.action
    assert {pb.rotation_mode for pb in obj.pose.bones} == {'ZXY'}
    rig_map = refit.api.detect_rig(obj)
    assert rig_map.scheme == "Bandai Namco"
    result = refit.api.edit_action(obj, [], frame_range=(1, 60))
    err_cm = np.linalg.norm(world_keypoints(refit, obj, result.action, (1, 60))
                            - world_keypoints(refit, obj, source, (1, 60)), axis=-1) * 100
    print(f"\nBandai BVH re-fit (60 frames): mean {err_cm.mean():.2f} cm, max {err_cm.max():.2f} cm, "
          f"timings {result.timings}")
    assert err_cm.mean() < 3.0
    # Frames after the re-fitted range keep the source's keys exactly.
    slot = refit.compat.slot_identifier(obj)
    src, new = fcurve_table(refit, source, slot), fcurve_table(refit, result.action, slot)
    for key, co in src.items():
        later = co[:, 0] > 60
        np.testing.assert_array_equal(new[key][new[key][:, 0] > 60], co[later])


def test_edits_change_only_their_frames(refit, walking_rig, stand_in_engine):
    obj = walking_rig
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    edits = [(30, 44, "raise the right arm"), (8, 20, "raise the right arm more")]
    result = refit.api.edit_action(obj, edits, seed=7, sampler="ddim", guidance=2.5)
    (call,) = stand_in_engine.calls
    assert call["shape"] == (48, 28, 3) and call["dtype"] == np.float32
    assert call["edits"] == [(7, 19, "raise the right arm more"), (29, 43, "raise the right arm")]
    assert (call["seed"], call["sampler"], call["guidance"]) == (7, "ddim", 2.5)
    assert [(e.first, e.last) for e in result.edits] == [(8, 20), (30, 44)]

    inside = lambda f: (8 <= f) & (f <= 20) | (30 <= f) & (f <= 44)  # noqa: E731
    src, new = fcurve_table(refit, source, slot), fcurve_table(refit, result.action, slot)
    changed = set()
    for key, co in src.items():
        keep = ~inside(co[:, 0])
        out = new[key]
        np.testing.assert_array_equal(out[~inside(out[:, 0])], co[keep], err_msg=str(key))
        if not np.array_equal(out, co):
            changed.add(key[0].split('"')[1])
    assert changed and changed <= {"R_Collar", "R_Shoulder", "R_Elbow", "R_Wrist", "Pelvis", "Spine1",
                                   "Spine2", "Spine3", "Neck", "Head", "L_Collar", "L_Shoulder",
                                   "L_Elbow", "L_Wrist", "L_Hip", "R_Hip", "L_Knee", "R_Knee",
                                   "L_Ankle", "R_Ankle", "L_Foot", "R_Foot"}
    # Inside the edits the right arm follows the engine's keypoints.
    target = stand_in_engine.edit_keypoints(world_keypoints(refit, obj, source).astype(np.float32), 24,
                                            [(7, 19, ""), (29, 43, "")])
    got = world_keypoints(refit, obj, result.action)
    frames = np.r_[7:20, 29:44]
    err_cm = np.linalg.norm(got[frames] - target[frames], axis=-1) * 100
    assert err_cm.mean() < 2.5, err_cm.mean(0)
    wrist = stand_in_engine.kp.KEYPOINT_INDEX["right_wrist"]
    assert (got[frames, wrist, 2] - world_keypoints(refit, obj, source)[frames, wrist, 2]).mean() > 0.1


def test_sparse_keys_outside_edits_stay(refit, stand_in_engine):
    """A hand-keyed action (keys every 8 frames, Bezier): its keys outside the edit stay as they were."""
    import bpy

    obj = build_refit_armature(refit)
    for frame in range(1, 42, 8):
        bpy.context.scene.frame_set(frame)
        for pb in obj.pose.bones:
            pb.rotation_quaternion = (1.0, 0.1 * np.sin(frame), 0.0, 0.05 * frame / 40)
            pb.keyframe_insert("rotation_quaternion", frame=frame)
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    src = fcurve_table(refit, source, slot)
    values_at = {(fc.data_path, fc.array_index, f): fc.evaluate(f)
                 for fc in refit.compat.fcurves(source, slot) for f in (14, 30)}
    result = refit.api.edit_action(obj, [(15, 29, "raise the right arm")])
    new = fcurve_table(refit, result.action, slot)
    for fc in refit.compat.fcurves(result.action, slot):
        key = (fc.data_path, fc.array_index)
        co = new[key]
        outside = (co[:, 0] < 15) | (co[:, 0] > 29)
        kept = co[outside]
        # Source keys outside the span, plus a source-valued key on each edge frame.
        src_out = src[key][(src[key][:, 0] < 15) | (src[key][:, 0] > 29)]
        assert {tuple(k) for k in src_out} <= {tuple(k) for k in kept}
        for f in (14, 30):
            assert fc.evaluate(f) == pytest.approx(values_at[key + (f,)], abs=1e-6)


def test_missing_engine_is_reported(refit, walking_rig):
    try:
        __import__(refit.package.__name__ + ".core.engine")
    except ModuleNotFoundError:
        pass
    else:
        pytest.skip("the editing engine is installed")
    before = _snapshot(walking_rig)
    with pytest.raises(refit.api.MissingDependencyError, match="editing engine is not installed/trained"):
        refit.api.edit_action(walking_rig, [(1, 10, "wave")])
    assert _snapshot(walking_rig) == before


@pytest.mark.parametrize("edits, frame_range, message", [
    ([(5, 10, "   ")], None, "has no instruction"),
    ([(40, 60, "wave")], None, r"covers frames 40-60, outside the action's frames 1-48"),
    ([(0, 10, "wave")], None, "outside the action's frames"),
    ([(5, 20, "wave"), (20, 30, "bow")], None, "overlap"),
    ([(12, 5, "wave")], None, "is after last frame"),
    ([], (30, 60), "frame range 30-60 is outside"),
])
def test_bad_requests_change_nothing(refit, walking_rig, stand_in_engine, edits, frame_range, message):
    before = _snapshot(walking_rig)
    with pytest.raises(ValueError, match=message):
        refit.api.edit_action(walking_rig, edits, frame_range=frame_range)
    assert _snapshot(walking_rig) == before
    assert not stand_in_engine.calls


def test_bad_objects(refit):
    import bpy

    with pytest.raises(ValueError, match="nothing is selected"):
        refit.api.edit_action(None, [])
    mesh = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    with pytest.raises(ValueError, match="'Cube' \\(mesh\\)"):
        refit.api.edit_action(mesh, [])
    rig = build_refit_armature(refit)
    with pytest.raises(ValueError, match="has no action"):
        refit.api.edit_action(rig, [])


def test_unmapped_rig(refit):
    import bpy

    arm = bpy.data.armatures.new("Odd")
    obj = bpy.data.objects.new("Odd", arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    for i, name in enumerate(("foo", "bar", "baz")):
        bone = arm.edit_bones.new(name)
        bone.head, bone.tail = (0, 0, i), (0, 0, i + 1)
    bpy.ops.object.mode_set(mode='OBJECT')
    obj.pose.bones["foo"].keyframe_insert("location", frame=1)
    obj.pose.bones["foo"].keyframe_insert("location", frame=10)
    before = _snapshot(obj)
    with pytest.raises(ValueError, match="cannot map this rig: closest naming scheme"):
        refit.api.edit_action(obj, [])
    assert _snapshot(obj) == before


def test_euler_values_match_blender(refit):
    """Every Euler order: the written angles rebuild the rotation and stay continuous like Blender's."""
    import mathutils

    rng = np.random.default_rng(0)
    angles = np.cumsum(rng.normal(scale=0.4, size=(60, 3)), 0)  # wanders past +-pi
    for order in ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"):
        mats = np.array([np.array(mathutils.Euler(a, order).to_matrix()) for a in angles])
        keep = np.zeros(60, dtype=bool)
        keep[:3] = True
        source = {"rotation_euler": angles}
        channel, values = refit.write.channel_values(order, mats, source, keep)
        assert channel == "rotation_euler"
        np.testing.assert_allclose(values[:3], angles[:3])
        rebuilt = np.array([np.array(mathutils.Euler(v, order).to_matrix()) for v in values])
        np.testing.assert_allclose(rebuilt, mats, atol=1e-9)
        # As continuous as Blender's own compatible Euler.
        blender = [mathutils.Euler(angles[2], order)]
        for m in mats[3:]:
            blender.append(mathutils.Matrix(m).to_euler(order, blender[-1]))
        ours = np.abs(np.diff(values[2:], axis=0)).sum()
        theirs = np.abs(np.diff(np.array([list(e) for e in blender]), axis=0)).sum()
        assert ours <= theirs + 1e-6, order


def test_quaternions_are_sign_continuous(refit):
    rng = np.random.default_rng(1)
    q = rng.normal(size=(40, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.cumsum(q * 0.1, 0) + np.array([1.0, 0, 0, 0])
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    from importlib import import_module

    rot = import_module(refit.package.__name__ + ".core.rotations")
    mats = rot.quaternion_to_matrix(q)
    source = {"rotation_quaternion": -q, "rotation_axis_angle": np.zeros((40, 4))}
    keep = np.zeros(40, dtype=bool)
    keep[0] = True  # the source's first frame has the opposite sign: the rest must follow it
    _, values = refit.write.channel_values('QUATERNION', mats, source, keep)
    assert (np.sum(values[1:] * values[:-1], -1) > 0).all()
    np.testing.assert_allclose(rot.quaternion_to_matrix(values), mats, atol=1e-9)
