"""The writer (blender/write.py): the pose formula solved through the rig's real chain, the
values of every rotation mode, the keys merged into a copy of the source, the names of results."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import fcurve_table, snapshot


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
        np.testing.assert_allclose(rebuilt, mats, atol=1e-6)  # mathutils is float32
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


def test_merged_keys_replace_each_edited_span_and_keep_the_rest(refit):
    """Two edited spans: the source's keys inside both are replaced by the fit's, every frame
    has one key, and a span edge the source has no key at gets one with the source's value; a
    right edge carries the interpolation of the source segment it sits in. New keys carry
    Blender's own defaults."""
    write = refit.write
    frames = np.arange(1, 21)
    old = write._new_keys(frames[::2].astype(float), frames[::2].astype(float))   # keys on 1, 3, ..., 19
    bezier = write._enum_value("interpolation", 'BEZIER')
    old["interpolation"][frames[::2] == 15] = bezier                               # the segment 15-17
    keep = ~(((frames >= 5) & (frames <= 7)) | ((frames >= 12) & (frames <= 15)))
    values = np.where(keep, frames, 100 + frames).astype(float)                   # source value where kept
    spans = write.edited_spans(frames, keep)
    assert spans == [(5, 7), (12, 15)]
    merged = write._merge_keys(old, frames, values, keep, spans)
    got = dict(zip(merged["co"][:, 0].tolist(), merged["co"][:, 1].tolist()))
    assert len(got) == len(merged["co"])                                          # one key per frame
    expected = {f: f for f in range(1, 20, 2) if not (5 <= f <= 7 or 12 <= f <= 15)}
    expected.update({f: 100 + f for f in (5, 6, 7, 12, 13, 14, 15)})
    expected.update({4: 4, 8: 8, 16: 16})          # edges without a source key; 11 has one
    assert got == pytest.approx({float(k): float(v) for k, v in expected.items()})
    interpolation = dict(zip(merged["co"][:, 0].tolist(), merged["interpolation"].tolist()))
    linear = write._enum_value("interpolation", 'LINEAR')
    assert interpolation[16.0] == bezier and interpolation[4.0] == interpolation[8.0] == linear
    new = write._new_keys(np.arange(3.0), np.zeros(3))
    assert (new["back"] == np.float32(1.70158)).all() and (new["amplitude"] == np.float32(0.8)).all() \
        and (new["period"] == np.float32(4.1)).all()
    assert write.edited_spans(frames, np.ones(20, bool)) == [] and write.edited_spans(frames, frames < 18) == [(18, 20)]


def _rotations(rng, shape, scale=0.8):
    from importlib import import_module

    return import_module("refit_addon.core.rotations").axis_angle_to_matrix(rng.normal(scale=scale, size=shape + (3,)))


def _rigid(rotation, translation):
    m = np.tile(np.eye(4), rotation.shape[:-2] + (1, 1))
    m[..., :3, :3], m[..., :3, 3] = rotation, translation
    return m


def _posed(rest, parents, basis):
    """Blender's pose formula (inherit rotation and scale, local location), parents first."""
    pose = np.empty_like(basis)
    for b, p in enumerate(parents):
        offset = np.linalg.inv(rest[p]) @ rest[b] if p >= 0 else rest[b]
        pose[:, b] = (pose[:, p] if p >= 0 else np.eye(4)) @ offset @ basis[:, b]
    return pose


def test_solve_bases_inverts_the_pose_formula_through_unmapped_bones(refit):
    """Mapped bones under unmapped ones (a twist chain between spine and neck, a root bone above
    the pelvis): the solved bases, posed by Blender's formula with the unmapped bones' own
    animation, give every mapped bone the world rotation asked for and the pelvis its head."""
    rng = np.random.default_rng(3)
    names = ("Root", "Hips", "Spine", "TwistA", "TwistB", "Neck", "Arm")
    parents = np.array([-1, 0, 1, 2, 3, 4, 1])
    mapped = ("Hips", "Spine", "Neck", "Arm")
    t, b = 5, len(names)
    rest = _rigid(_rotations(rng, (b,)), rng.normal(size=(b, 3)))
    source_basis = _rigid(_rotations(rng, (t, b), 0.4), rng.normal(scale=0.1, size=(t, b, 3)))
    objects = _rigid(_rotations(rng, (t,), 0.3), rng.normal(size=(t, 3)))
    motion = refit.read.ArmatureMotion("Rig", names, parents, np.zeros(b, bool), np.arange(1, t + 1), objects,
                                       _posed(rest, parents, source_basis), rest, {})
    wanted = source_basis.copy()                        # the unmapped bones keep their own animation
    for n in mapped:
        wanted[:, names.index(n), :3, :3] = _rotations(rng, (t,))
    wanted[:, 1, :3, 3] = rng.normal(size=(t, 3))       # the pelvis moves
    world = objects[:, None] @ _posed(rest, parents, wanted)
    index = [names.index(n) for n in mapped]
    track = refit.write.PoseTrack(mapped, world[:, index, :3, :3], "Hips", world[:, 1, :3, 3])
    bases = refit.write.solve_bases(motion, track)
    assert list(bases) == list(mapped)
    for n in mapped:
        np.testing.assert_allclose(bases[n].rotation, wanted[:, names.index(n), :3, :3], atol=1e-9, err_msg=n)
    np.testing.assert_allclose(bases["Hips"].location, wanted[:, 1, :3, 3], atol=1e-9)
    assert all(bases[n].location is None for n in ("Spine", "Neck", "Arm"))


def test_axis_angle_converts_both_ways(refit):
    """Blender's axis-angle (angle, x, y, z) with an axis of any length; a zero rotation keeps
    the axis of the frame before (the first frame: the source's)."""
    write = refit.write
    aa = np.array([[0.6, 0.0, 0.5, 0.0], [1.2, 0.0, 0.0, 3.0], [2.0, 1.0, 2.0, 2.0]])
    q = write._axis_angle_to_quaternion(aa)
    axes = aa[:, 1:] / np.linalg.norm(aa[:, 1:], axis=1, keepdims=True)
    np.testing.assert_allclose(q, np.c_[np.cos(aa[:, :1] / 2), np.sin(aa[:, :1] / 2) * axes], atol=1e-12)
    half = np.sin(0.3)
    turns = np.array([[1.0, 0, 0, 0], [np.cos(0.3), half, 0, 0], [np.cos(0.3), 0, half, 0], [1.0, 0, 0, 0],
                      [1.0, 0, 0, 0]])
    source = np.array([[0.0, 0.0, 0.0, 1.0]] * 5)
    got = write._quaternion_to_axis_angle(turns, source)
    np.testing.assert_allclose(got, [[0, 0, 0, 1], [0.6, 1, 0, 0], [0.6, 0, 1, 0], [0, 0, 1, 0], [0, 0, 1, 0]],
                               atol=1e-12)


def test_a_turn_past_half_a_circle_stays_continuous(refit):
    """Each frame is made continuous with the one before it, not with the first: a bone turning
    340 degrees keeps its quaternion's sign, and Euler angles follow steps of 2 radians."""
    from importlib import import_module

    rot = import_module(refit.package.__name__ + ".core.rotations")
    angles = np.radians(np.linspace(0, 340, 35))
    mats = rot.axis_angle_to_matrix(np.c_[np.zeros((35, 2)), angles])
    keep = np.zeros(35, bool)
    keep[0] = True
    source = {"rotation_quaternion": np.tile([1.0, 0, 0, 0], (35, 1)),
              "rotation_axis_angle": np.tile([0.0, 0, 0, 1], (35, 1)), "rotation_euler": np.zeros((35, 3))}
    _, q = refit.write.channel_values('QUATERNION', mats, source, keep)
    assert (np.sum(q[1:] * q[:-1], -1) > 0).all() and q[-1, 0] < 0
    _, aa = refit.write.channel_values('AXIS_ANGLE', mats, source, keep)
    np.testing.assert_allclose(aa[1:, 0], angles[1:], atol=1e-9)          # the angle grows past pi
    steps = 2.0 * np.arange(12)
    spun = rot.axis_angle_to_matrix(np.c_[np.zeros((12, 2)), np.mod(steps, 2 * np.pi)][:, ::-1].copy())
    keep = np.zeros(12, bool)
    keep[0] = True
    _, euler = refit.write.channel_values('XYZ', spun, {"rotation_euler": np.zeros((12, 3))}, keep)
    np.testing.assert_allclose(euler, np.c_[steps, np.zeros((12, 2))], atol=1e-9)


def test_results_are_named_by_generation(refit):
    name = refit.write.refit_action_name
    assert [name(n) for n in ("walk", "walk.refit", "walk.refit.001", "walk.refit2", "walk.refit2.003",
                              "walk.refit12", "walk.refitted")] == \
        ["walk.refit", "walk.refit2", "walk.refit2", "walk.refit3", "walk.refit3", "walk.refit13",
         "walk.refitted.refit"]


def test_a_bone_under_a_scaled_parent_must_inherit_its_scale(refit, walking_rig):
    """Inherit Scale other than Full is refused under a parent scaled in the motion, and only
    there: an unscaled parent (or one off 1 by float noise, as an import leaves it) is fine."""
    bones, shoulder = walking_rig.data.bones, walking_rig.pose.bones["L_Shoulder"]
    bones["L_Elbow"].inherit_scale = 'NONE'
    shoulder.scale = (1.00005, 1.0, 1.0)
    shoulder.keyframe_insert("scale", frame=1)
    refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12))
    shoulder.scale = (1.3, 1.3, 1.3)
    shoulder.keyframe_insert("scale", frame=1)
    before = snapshot(walking_rig)
    with pytest.raises(ValueError) as err:
        refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12))
    assert str(err.value) == ("ReFit needs mapped bones to inherit rotation (and scale, under a scaled parent) "
                              "and use local location; change Bone Properties > Relations for: L_Elbow")
    assert snapshot(walking_rig) == before
    bones["L_Elbow"].inherit_scale = 'FULL'
    refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12))


def test_a_failing_write_leaves_nothing_behind(refit, walking_rig, monkeypatch):
    """write_action fails half-way through its F-curves: the armature is back on the source,
    through the slot it had, and the half-written copy is gone."""
    import bpy

    job = refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12))
    job.solve()
    slot = refit.compat.slot_identifier(walking_rig)
    calls = []

    def failing(fcurve, keys):
        calls.append(fcurve.data_path)
        if len(calls) == 5:
            raise RuntimeError("out of memory")

    monkeypatch.setattr(refit.write, "_set_keys", failing)
    names = sorted(bpy.data.actions.keys())
    with pytest.raises(RuntimeError, match="out of memory"):
        job.finish()
    assert sorted(bpy.data.actions.keys()) == names and walking_rig.animation_data.action.name == "walk"
    assert refit.compat.slot_identifier(walking_rig) == slot


def _slotted(refit):
    if not refit.compat.SLOTTED:
        pytest.skip("actions have slots from Blender 4.4 on")


def test_a_shared_action_is_edited_through_the_armatures_own_slot(refit, walking_rig):
    """An action whose first slot animates something else: the edit writes and assigns the
    armature's slot, and the other slot's curves stay the source's."""
    _slotted(refit)
    compat, action = refit.compat, walking_rig.animation_data.action
    first = compat.slot_identifier(walking_rig)
    walker = action.slots.new(id_type='OBJECT', name="Walker").identifier
    for fc in list(compat.fcurves(action, first)):
        copy = compat.new_fcurve(action, walker, fc.data_path, fc.array_index, fc.group.name if fc.group else "")
        copy.keyframe_points.add(len(fc.keyframe_points))
        co = np.empty(2 * len(fc.keyframe_points), np.float32)
        fc.keyframe_points.foreach_get("co", co)
        copy.keyframe_points.foreach_set("co", co)
        copy.update()
    compat.assign_action(walking_rig, action, walker)
    assert compat.slot_identifier(walking_rig) == walker and action.slots[0].identifier == first
    result = refit.api.edit_action(walking_rig, [], frame_range=(1, 12))
    assert compat.slot_identifier(walking_rig) == walker
    source, new = fcurve_table(refit, action, first), fcurve_table(refit, result.action, first)
    assert source.keys() == new.keys() and all(np.array_equal(source[k], new[k]) for k in source)
    written = fcurve_table(refit, result.action, walker)
    assert written.keys() >= fcurve_table(refit, action, walker).keys() and len(written) > len(source) / 2


def test_an_action_not_assigned_is_edited_through_its_own_slot(refit, walking_rig):
    """``action=`` another take whose slot has another name than the armature's: the result
    is written through that take's slot and animates the armature."""
    _slotted(refit)
    compat = refit.compat
    other = walking_rig.animation_data.action.copy()
    other.slots[0].name_display = "Take two"
    slot = other.slots[0].identifier
    assert slot != compat.slot_identifier(walking_rig)
    result = refit.api.edit_action(walking_rig, [], action=other, frame_range=(1, 12))
    assert result.source == other and compat.slot_identifier(walking_rig) == slot
    assert len(compat.fcurves(result.action, slot)) == len(compat.fcurves(other, slot)) > 0


def test_a_parents_scale_is_read_along_its_own_axes(refit):
    """Scale (sqrt 1.5, sqrt 0.5, 1) on a bone lying at 45 degrees: each row of its matrix has
    length 1, each column (its own axes) does not. It is a scaled parent, so a child that does
    not inherit scale is refused."""
    import bpy

    arm = bpy.data.armatures.new("Diagonal")
    obj = bpy.data.objects.new("Diagonal", arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode='EDIT')
    parent = arm.edit_bones.new("Parent")
    parent.head, parent.tail, parent.roll = (0, 0, 0), (-np.sqrt(0.5), np.sqrt(0.5), 0), 0.0
    child = arm.edit_bones.new("Child")
    child.head, child.tail, child.parent = parent.tail, (-1.0, 1.5, 0.0), parent
    bpy.ops.object.mode_set(mode='OBJECT')
    arm.bones["Child"].inherit_scale = 'NONE'
    obj.pose.bones["Parent"].scale = (np.sqrt(1.5), np.sqrt(0.5), 1.0)
    obj.pose.bones["Parent"].keyframe_insert("scale", frame=1)
    motion = refit.read.sample_motion(obj, range(1, 3))
    pose = motion.pose_matrices[0, motion.bone_names.index("Parent"), :3, :3]
    np.testing.assert_allclose(np.linalg.norm(pose, axis=1), 1.0, atol=1e-6)        # rows
    assert not np.allclose(np.linalg.norm(pose, axis=0), 1.0, atol=1e-3)             # columns
    with pytest.raises(ValueError, match="Relations for: Child$"):
        refit.write.check_bones(obj, motion, ["Child"])
