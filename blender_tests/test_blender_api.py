"""The scripting API on real armatures: re-fit accuracy, what is written, what is kept, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from helpers import build_refit_armature, fcurve_table, import_bvh, snapshot, world_keypoints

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
    assert abs(err_cm.max() - result.max_fit_error_cm) < 0.1
    # The source is untouched, and every F-curve is still there in the result.
    assert fcurve_table(refit, source, refit.compat.slot_identifier(obj)).keys() == before.keys()
    for key, co in fcurve_table(refit, source, refit.compat.slot_identifier(obj)).items():
        np.testing.assert_array_equal(co, before[key])
    assert fcurve_table(refit, result.action, refit.compat.slot_identifier(obj)).keys() == before.keys()
    # A result edited again names its generation; another take of the same source is numbered.
    again = refit.api.edit_action(obj, [], action=result.action, frame_range=(1, 12))
    assert again.action.name == "walk.refit2"
    assert refit.api.edit_action(obj, [], action=source, frame_range=(1, 12)).action.name == "walk.refit.001"
    assert json.loads(again.action["refit"])["chain"] == [[], []]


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
    # Without the pose initializer's weights the fit starts from Bandai's on-its-side rest pose
    # and measured 3.6 cm here; the bound leaves room for that. What this layer owns is exact:
    # the written keys reproduce the fitted pose.
    assert err_cm.mean() < 5.0
    assert abs(err_cm.mean() - result.fit_error_cm) < 0.05
    # Frames after the re-fitted range keep the source's keys exactly.
    slot = refit.compat.slot_identifier(obj)
    src, new = fcurve_table(refit, source, slot), fcurve_table(refit, result.action, slot)
    for key, co in src.items():
        later = co[:, 0] > 60
        np.testing.assert_array_equal(new[key][new[key][:, 0] > 60], co[later])


def test_the_add_on_edits_with_the_fast_sampler_unless_told(refit, walking_rig, stand_in_engine):
    import bpy

    refit.api.edit_action(walking_rig, [(30, 44, "raise the right arm")], foot_lock=False)
    (call,) = stand_in_engine.calls
    assert call["sampler"] == refit.api.DEFAULT_SAMPLER == "ddim"
    assert bpy.context.scene.refit.sampler == "ddim"                      # the panel
    assert bpy.ops.refit.edit_motion.get_rna_type().properties["sampler"].default == "ddim"


def test_edits_change_only_their_frames(refit, walking_rig, stand_in_engine):
    obj = walking_rig
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    edits = [(30, 44, "raise the right arm"), (8, 20, "raise the right arm more")]
    result = refit.api.edit_action(obj, edits, seed=7, sampler="ddim", guidance=2.5, foot_lock=False,
                                   keep_other_parts=False)
    (call,) = stand_in_engine.calls
    assert call["shape"] == (48, 28, 3) and call["dtype"] == np.float32
    assert call["edits"] == [(7, 19, "raise the right arm more"), (29, 43, "raise the right arm")]
    assert (call["seed"], call["sampler"], call["guidance"], call["foot_lock"], call["keep_other_parts"]) == \
        (7, "ddim", 2.5, False, False)
    assert [(e.first, e.last) for e in result.edits] == [(8, 20), (30, 44)]
    assert result.notes == ()      # keep_other_parts=False: nothing was held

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
    stand_in_engine.calls.pop()
    got = world_keypoints(refit, obj, result.action)
    frames = np.r_[7:20, 29:44]
    err_cm = np.linalg.norm(got[frames] - target[frames], axis=-1) * 100
    assert err_cm.mean() < 2.5, err_cm.mean(0)
    wrist = stand_in_engine.kp.KEYPOINT_INDEX["right_wrist"]
    assert (got[frames, wrist, 2] - world_keypoints(refit, obj, source)[frames, wrist, 2]).mean() > 0.1


def test_the_result_says_which_parts_an_instruction_moved(refit, walking_rig, stand_in_engine):
    result = refit.api.edit_action(walking_rig, [(10, 20, "raise the right arm"), (30, 40, "raise the right arm")],
                                   sampler="ddim")
    assert stand_in_engine.calls[0]["keep_other_parts"] is True     # the default
    assert result.notes == ("'raise the right arm' moved the right arm; the rest kept its pose (Keep Other Parts)",)


def test_sparse_keys_outside_edits_stay(refit, stand_in_engine):
    """A hand-keyed action (keys every 8 frames, Bezier): its keys outside the edit stay as they were."""
    import bpy

    obj = build_refit_armature(refit)
    for pb in obj.pose.bones:
        pb.rotation_mode = 'QUATERNION'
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
        if key not in src:  # the root's location, unkeyed in the source: 0 outside the span
            assert key[0].endswith('"Pelvis"].location')
            assert [fc.evaluate(f) for f in (1, 14, 30, 41)] == pytest.approx([0, 0, 0, 0], abs=1e-6)
            continue
        # Source keys outside the span, plus a source-valued key on each edge frame.
        src_out = src[key][(src[key][:, 0] < 15) | (src[key][:, 0] > 29)]
        assert {tuple(k) for k in src_out} <= {tuple(k) for k in co[outside]}
        for f in (14, 30):
            assert fc.evaluate(f) == pytest.approx(values_at[key + (f,)], abs=1e-6)


def test_missing_engine_is_reported(refit, walking_rig):
    """Without the engine module or its trained weights, an edit says so and changes nothing."""
    from importlib import import_module

    try:
        engine = import_module(refit.package.__name__ + ".core.engine")
    except ModuleNotFoundError:
        pass
    else:
        if engine.EDITOR_PATH.exists():
            pytest.skip("the editing engine is installed and trained")
    before = snapshot(walking_rig)
    with pytest.raises(refit.api.MissingDependencyError, match="editing engine is not installed/trained"):
        refit.api.edit_action(walking_rig, [(1, 10, "wave")])
    assert snapshot(walking_rig) == before


@pytest.mark.parametrize("edits, frame_range, message", [
    ([(5, 10, "   ")], None, "has no instruction"),
    ([(40, 60, "wave")], None, r"covers frames 40-60, outside the action's frames 1-48"),
    ([(0, 10, "wave")], None, "outside the action's frames"),
    ([(5, 20, "wave"), (20, 30, "bow")], None, "overlap"),
    ([(12, 5, "wave")], None, "is after last frame"),
    ([], (30, 60), "frame range 30-60 is outside"),
    (None, None, "edits must be a list"),
    ([(5, 10, 7)], None, "the instruction must be text"),
    ([(float("nan"), 10, "wave")], None, "frames must be whole numbers"),
    ([], (True, 40), r"frame_range must be \(first, last\) whole frame numbers, got \(True, 40\)"),
    ([], (2.5, 40), "whole frame numbers"),
    ([], (1, 20, 30), r"frame_range must be \(first, last\) frames"),
    ([], ("1", 40), r"frame_range must be \(first, last\) whole frame numbers, got \('1', 40\)"),
    ([], (0, 40), "frame range 0-40 is outside the action's frames 1-48"),
    ([], (30, 20), "frame range 30-20 is outside the action's frames 1-48"),
])
def test_bad_requests_change_nothing(refit, walking_rig, stand_in_engine, edits, frame_range, message):
    before = snapshot(walking_rig)
    with pytest.raises(ValueError, match=message):
        refit.api.edit_action(walking_rig, edits, frame_range=frame_range)
    assert snapshot(walking_rig) == before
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
    for other in ("Armature", rig.data):                 # a name, the armature's data: not the object
        with pytest.raises(ValueError) as err:
            refit.api.edit_action(other, [])
        assert str(err.value) == f"ReFit edits an armature object, got {other!r} ({type(other).__name__})"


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
    before = snapshot(obj)
    with pytest.raises(ValueError, match="cannot map this rig: closest naming scheme"):
        refit.api.edit_action(obj, [])
    assert snapshot(obj) == before


def test_sampling_leaves_skinned_meshes_out_and_restores_everything(refit, walking_rig):
    import bpy

    obj = walking_rig
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(0, 0, 1))
    mesh = bpy.context.active_object
    mesh.modifiers.new("Armature", 'ARMATURE').object = obj
    bpy.context.view_layer.objects.active = obj
    bpy.context.scene.frame_set(17)
    assert refit.read.deforming_meshes(obj) == [mesh]
    seen = []
    with refit.read.sampling_state(obj, bpy.context.scene):
        seen.append(mesh.hide_viewport)
    assert seen == [True] and not mesh.hide_viewport and bpy.context.scene.frame_current == 17
    with_mesh = refit.read.sample_motion(obj, range(1, 11))
    bpy.data.objects.remove(mesh)
    without = refit.read.sample_motion(obj, range(1, 11))
    np.testing.assert_array_equal(with_mesh.pose_matrices, without.pose_matrices)


def test_solve_on_a_thread_and_cancel(refit, walking_rig):
    """The modal operator's path: prepare on the main thread, solve on a worker, finish on the main thread."""
    import threading

    import bpy

    obj = walking_rig
    before = snapshot(obj)
    job = refit.api.prepare_edit(obj, [], frame_range=(1, 12))
    worker = threading.Thread(target=job.solve)
    worker.start()
    worker.join(120)
    assert snapshot(obj) == before  # solving touched nothing
    result = job.finish()
    assert result.action.name == "walk.refit" and job.progress[0] > 0.9

    cancelled = refit.api.prepare_edit(obj, [], action=bpy.data.actions["walk"], frame_range=(1, 12))
    cancelled.cancel()
    with pytest.raises(refit.api.Cancelled):
        cancelled.solve()
    with pytest.raises(RuntimeError, match="before solve"):
        cancelled.finish()


def test_object_animation_is_kept(refit, walking_rig):
    """F-curves of the armature object itself (not its bones) are copied, and the fit works in world space."""
    obj = walking_rig
    action = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    fc = refit.compat.new_fcurve(action, slot, "location", 0, "Object Transforms")
    fc.keyframe_points.add(2)
    fc.keyframe_points.foreach_set("co", np.array([1, 0.0, 48, 2.0], dtype=np.float32))
    fc.update()
    result = refit.api.edit_action(obj, [], frame_range=(1, 16))
    new = fcurve_table(refit, result.action, slot)
    np.testing.assert_array_equal(new[("location", 0)], [[1, 0.0], [48, 2.0]])
    err = np.linalg.norm(world_keypoints(refit, obj, result.action, (1, 16))
                         - world_keypoints(refit, obj, action, (1, 16)), axis=-1)
    assert err.mean() * 100 == pytest.approx(result.fit_error_cm, abs=0.05)
    assert result.action["refit_source"] == action


def test_bones_that_do_not_inherit_rotation_are_refused(refit, walking_rig):
    walking_rig.data.bones["L_Elbow"].use_inherit_rotation = False
    before = snapshot(walking_rig)
    with pytest.raises(ValueError, match="Bone Properties > Relations for: L_Elbow"):
        refit.api.edit_action(walking_rig, [])
    assert snapshot(walking_rig) == before


def test_the_api_edits_with_an_editor_it_is_handed(refit, walking_rig):
    """``editor=`` replaces loading the model: tools and tests hand one in, nothing is swapped."""
    from helpers import StandInEngine

    editor = StandInEngine(refit)
    result = refit.api.edit_action(walking_rig, [(5, 20, "raise the right hand")], editor=editor, seed=4)
    (call,) = editor.calls
    assert call["seed"] == 4 and call["sampler"] == refit.api.DEFAULT_SAMPLER
    assert result.action.name == "walk.refit"
    assert "the right arm" in result.notes[0]


def test_the_fit_is_handed_the_sources_floor(refit, walking_rig, stand_in_engine, monkeypatch):
    """The pose fit keeps the feet above the lowest the source's feet go (posefit.FLOOR_*)."""
    from importlib import import_module

    posefit = import_module(refit.package.__name__ + ".core.posefit")
    feet = import_module(refit.package.__name__ + ".core.feet")
    floors, real = [], posefit.fit_edit

    def spy(*args, floor=None, **kwargs):
        floors.append(floor)
        return real(*args, floor=floor, **kwargs)

    monkeypatch.setattr(posefit, "fit_edit", spy)
    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    job.solve()
    assert floors == [pytest.approx(feet.ground_height(job.keypoints))]


def test_cancel_stops_the_pose_fit_at_its_next_step(refit, walking_rig):
    """Esc during the fit takes effect after one Adam step, not after the whole fit."""
    job = refit.api.prepare_edit(walking_rig, [])
    seen, real = [], job._step

    def step(fraction, text):
        seen.append(text)
        if text == "Fitting the rig" and fraction > 0.6:   # the fit's first step reports: cancel now
            job.cancel()
        real(fraction, text)

    job._step = step
    with pytest.raises(refit.api.Cancelled):
        job.solve()
    assert seen.count("Fitting the rig") == 2 and job._solved is None


def test_a_source_renamed_while_working_is_still_the_source(refit, walking_rig, stand_in_engine):
    """Another action taking the source's name before the result is written does not become it."""
    import bpy

    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    job.solve()
    source = bpy.data.actions["walk"]
    source.name = "walk renamed"
    impostor = bpy.data.actions.new("walk")
    result = job.finish()
    assert result.source == source and result.action["refit_source"] == source
    assert result.action != impostor and len(refit.compat.fcurves(result.action, job.slot_id)) > 0


def test_bones_renamed_while_working_are_reported_and_nothing_changes(refit, walking_rig, stand_in_engine):
    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    job.solve()
    walking_rig.pose.bones["R_Elbow"].name = "R_Forearm"
    before = snapshot(walking_rig)
    with pytest.raises(ValueError, match="R_Elbow"):
        job.finish()
    assert snapshot(walking_rig) == before


def test_a_failing_write_leaves_the_armature_on_the_action_it_had(refit, walking_rig, stand_in_engine, monkeypatch):
    """Editing another action than the assigned one, a failure ends on the assigned one."""
    import bpy

    other = walking_rig.animation_data.action.copy()
    other.name = "other take"
    assigned = walking_rig.animation_data.action
    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")], action=other)
    job.solve()

    def failing(*args, **kwargs):                  # the result is written and assigned, then this fails
        raise RuntimeError("disk full")

    monkeypatch.setattr(refit.api.json, "dumps", failing)
    names = sorted(bpy.data.actions.keys())
    with pytest.raises(RuntimeError, match="disk full"):
        job.finish()
    assert walking_rig.animation_data.action == assigned
    assert sorted(bpy.data.actions.keys()) == names


def test_a_missing_weights_file_is_a_bad_request_not_a_missing_package(refit, walking_rig, tmp_path):
    before = snapshot(walking_rig)
    with pytest.raises(ValueError) as err:
        refit.api.edit_action(walking_rig, [(5, 20, "raise the right hand")], weights=tmp_path / "nope.safetensors")
    assert str(err.value) == (f"no editing model file at {tmp_path / 'nope.safetensors'}: name a file "
                              "scripts/train.py wrote, or leave weights unset for the shipped model")
    assert snapshot(walking_rig) == before


def test_a_range_shorter_than_its_fades_is_edited_with_a_warning(refit, walking_rig, stand_in_engine):
    from importlib import import_module

    engine = import_module(refit.package.__name__ + ".core.engine")
    result = refit.api.edit_action(walking_rig, [(20, 26, "raise the right hand")])
    ((_, share),) = engine.faded_ranges(48, 24.0, [(19, 25, "raise the right hand")])
    assert share == pytest.approx(0.741, abs=1e-3)            # 7 frames between two fades of 5
    assert ("'raise the right hand' over frames 20-26 is shorter than its fades (0.2 s each side) and reaches "
            "only 74% of its change: lengthen the range") in result.warnings, result.warnings


def test_frames_the_rig_cannot_follow_are_named(refit):
    from importlib import import_module

    api = import_module(refit.package.__name__ + ".api")
    worst = np.array([1.0, 2.0, 17.0, 19.5, 3.0, 16.0, 1.0])
    (warning,) = api._fit_warnings(worst, np.arange(10, 17))
    assert warning == ("the rig follows the edit to within 15 cm except on frames 12-13, 15 (worst 19.5 cm at "
                       "frame 13): look there")
    assert api._fit_warnings(np.ones(5), np.arange(5)) == ()
    five, six = np.tile([20.0, 1.0], 5), np.tile([20.0, 1.0], 6)     # five and six separate frames
    assert "on frames 0, 2, 4, 6, 8 (worst" in api._fit_warnings(five, np.arange(10))[0]
    assert "on frames 0, 2, 4, 6, 8 and 1 more (worst" in api._fit_warnings(six, np.arange(12))[0]


def test_an_instruction_refit_does_not_know_is_said_before_and_after(refit, walking_rig):
    """The real engine: ``api.understand`` reads text before any edit; an edit of unknown text
    still runs, with a warning naming the closest known instruction, and the result and the
    action's record carry how each instruction was read."""
    noise, arm = refit.api.understand(["asdfgh", "raise the right hand higher"])
    assert not noise.known and arm.known and arm.parts == "the right arm"
    with pytest.raises(ValueError, match="texts must be a list"):
        refit.api.understand("asdfgh")
    result = refit.api.edit_action(walking_rig, [(5, 20, "asdfgh")], sampler="ddim")
    (reading,) = result.readings
    assert reading.text == "asdfgh" and not reading.known
    assert any(w.startswith("ReFit does not know 'asdfgh'; closest: '") for w in result.warnings), result.warnings
    (record,) = json.loads(result.action["refit"])["understood"]
    assert record["known"] is False and record["nearest"][0]["similarity"] < 0.55


def test_an_edit_that_follows_a_known_instruction_in_the_text_s_place_says_so(refit, walking_rig):
    """The real engine: "less arm swing" is nearest to more arm swing; the reader reads less, the
    edit follows a known less-arm-swing instruction, and the reading and the action's record say which."""
    result = refit.api.edit_action(walking_rig, [(5, 20, "less arm swing")], sampler="ddim")
    (reading,) = result.readings
    assert reading.asks == "less arm swing" and reading.follows is not None
    assert f"edited as '{reading.follows[0]}'" in reading.summary()
    (record,) = json.loads(result.action["refit"])["understood"]
    assert record["follows"]["text"] == reading.follows[0] and record["asks"] == "less arm swing"


def test_continue_path_writes_the_rest_of_the_action_carried(refit, walking_rig, stand_in_engine, monkeypatch):
    """The engine's shift (continue_path) reaches the bones: the frames after the range are
    written as the source moved by it (the root bone's location moves, every other bone keeps
    its rotation), and a note says the rest of the action continues from there."""
    import bpy

    def carried(m, joints):
        shift = np.zeros((len(joints), 3))
        shift[24:] = [0.3, 0.0, 0.0]                    # from the fade of frames 10-30 on: 30 cm along X
        unfaded = np.where((m.weight > 0)[:, None, None], m.unfaded, joints + shift[:, None])
        return dict(joints=m.joints + shift[:, None], unfaded=unfaded, shift=shift)

    stand_in_engine.answer_with(monkeypatch, carried)
    source = walking_rig.animation_data.action
    result = refit.api.edit_action(walking_rig, [(10, 30, "walk like an old man")], continue_path=True)
    assert any("continues from there (Continue Path)" in n for n in result.notes), result.notes
    assert not any("slides back" in w for w in result.warnings)
    scene = bpy.context.scene
    poses = {}
    for action in (source, result.action):
        walking_rig.animation_data.action = action
        scene.frame_set(40)
        poses[action.name] = ({b.name: np.array(b.matrix_basis) for b in walking_rig.pose.bones},
                              np.array(walking_rig.matrix_world @ walking_rig.pose.bones["Pelvis"].head))
    (src_basis, src_pelvis), (new_basis, new_pelvis) = poses[source.name], poses[result.action.name]
    np.testing.assert_allclose(new_pelvis - src_pelvis, [0.3, 0.0, 0.0], atol=2e-3)
    for name, basis in src_basis.items():
        if name != "Pelvis":
            np.testing.assert_allclose(new_basis[name][:3, :3], basis[:3, :3], atol=1e-4, err_msg=name)


def test_a_range_ending_off_the_path_says_how_to_keep_it(refit, walking_rig, stand_in_engine, monkeypatch):
    """Without Continue Path, a range that leaves the body 30 cm off its path where it fades
    out is named, with the way out."""
    def away(m, joints):
        moved = m.joints + (m.weight > 0)[:, None, None] * np.array([0.3, 0.0, 0.0])
        return dict(joints=moved, unfaded=moved)

    stand_in_engine.answer_with(monkeypatch, away)
    result = refit.api.edit_action(walking_rig, [(10, 30, "walk like an old man")], continue_path=False)
    assert ("'walk like an old man' ends 0.30 m off the original path: over the 0.2 s before frame 31 the character "
            "slides back to it; end the range on the action's last frame, or turn on Continue Path, to keep the new "
            "path") in result.warnings, result.warnings


def test_an_edit_kept_on_the_spot_says_so(refit, walking_rig, stand_in_engine, monkeypatch):
    """When the engine kept an in-place source on the spot (allow_travel off), a note says so."""
    import dataclasses

    stand_in_engine.answer_with(monkeypatch, lambda m, joints: dict(kept_in_place=True))
    result = refit.api.edit_action(walking_rig, [(10, 30, "walk faster")])
    assert ("the source stays on the spot, so the edit was kept there (Allow Travel lets it move the "
            "character)") in result.notes
    assert "allow_travel" in {f.name for f in dataclasses.fields(refit.api.EditOptions)}


def test_a_speed_that_fades_out_of_step_says_so(refit, walking_rig, stand_in_engine, monkeypatch):
    """A re-timed speed whose fade-out no rate in reach brings in step: the note gives the
    rate, and a warning says the feet may slide where the range fades out."""
    span = (9, 29, "walk faster")                          # scene frames 10-30 of an action from frame 1
    stand_in_engine.answer_with(monkeypatch, lambda m, joints: dict(retimed=((span, 1.27),), out_of_step=(span,)))
    result = refit.api.edit_action(walking_rig, [(10, 30, "walk faster")])
    assert ("'walk faster' over frames 10-30 plays the original 1.27 times as fast: its own poses and steps, "
            "re-timed") in result.notes, result.notes
    assert ("'walk faster' over frames 10-30: no rate within reach meets the original in step where the range "
            "fades out, so it plays 1.27 times as fast, the rate nearest in step, and the feet may slide in its "
            "last 0.2 s (a range that runs to the action's last frame does not fade out)") in result.warnings, \
        result.warnings


def test_a_style_played_at_its_pace_says_so(refit, walking_rig, stand_in_engine, monkeypatch):
    """A style the engine played at its real walks' pace: the note names the rate and the
    option that does it, not a speed's wording."""
    from importlib import import_module

    reading = import_module(refit.package.__name__ + ".core.understanding").Reading
    span = (9, 29, "walk like an old man")
    monkeypatch.setattr(stand_in_engine, "understand", lambda texts: [
        reading(t, "style", "the whole body", (("walk like an old man", 1.0),), True, pace=0.65) for t in texts])
    stand_in_engine.answer_with(monkeypatch, lambda m, joints: dict(retimed=((span, 0.65),)))
    result = refit.api.edit_action(walking_rig, [(10, 30, "walk like an old man")])
    assert ("'walk like an old man' over frames 10-30 plays the original 0.65 times as fast, the pace of that "
            "style's real walks, then restyles it (Style Sets the Pace)") in result.notes, result.notes
    assert not any("its own poses and steps" in n for n in result.notes)


def test_edit_action_uses_the_bone_map_it_is_given(refit, walking_rig):
    """A bone_map replaces the detected rig map: one that lacks a required bone is refused in
    words, and nothing is written."""
    import bpy

    actions = len(bpy.data.actions)
    with pytest.raises(ValueError, match="the rig map has no bone for .*pick them in the ReFit panel's Rig Map"):
        refit.api.edit_action(walking_rig, [], bone_map={"pelvis": "Pelvis"})
    assert len(bpy.data.actions) == actions and walking_rig.animation_data.action.name == "walk"


def test_progress_names_each_stage_in_order(refit, walking_rig, stand_in_engine):
    """What the panel's progress bar shows: every stage by name, fractions only growing, the
    engine's and the fit's own progress spread over their shares (0.1-0.6, 0.6-0.95)."""
    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    assert job.progress == (0.0, "Ready")
    seen, real = [], job._step
    job._step = lambda fraction, text: (seen.append((fraction, text)), real(fraction, text))
    job.solve()
    assert seen[:3] == [(0.02, "Loading the editing model"), (0.1, "Editing the motion"),
                        (pytest.approx(0.35), "Editing the motion")]        # the stand-in reports half done
    fit = [f for f, text in seen if text == "Fitting the rig"]
    assert fit[0] == 0.6 and len(fit) > 10 and fit[-1] == pytest.approx(0.95)
    assert seen[-1] == (0.95, "Writing keys") and len(seen) == 3 + len(fit) + 1
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and job.progress == (0.95, "Writing keys")


def test_timings_are_the_seconds_each_stage_took(refit, walking_rig, stand_in_engine):
    import time

    start = time.perf_counter()
    result = refit.api.edit_action(walking_rig, [(5, 20, "raise the right hand")])
    total = time.perf_counter() - start
    assert set(result.timings) == {"read_s", "engine_s", "fit_s", "write_s"}
    assert all(0 < s < total for s in result.timings.values()) and sum(result.timings.values()) < total


def test_the_record_on_the_result(refit, walking_rig, stand_in_engine):
    """``action["refit"]``: what the history, Show Source and the batch read back."""
    import re

    result = refit.api.edit_action(walking_rig, [(5, 20, "raise the right hand")], seed=3)
    record = json.loads(result.action["refit"])
    assert set(record) == {"source", "edits", "chain", "options", "fit_error_cm", "understood", "created"}
    assert record["source"] == "walk" and record["edits"] == [[5, 20, "raise the right hand"]]
    assert record["chain"] == [[[5, 20, "raise the right hand"]]] and record["options"]["seed"] == 3
    assert record["fit_error_cm"] == round(result.fit_error_cm, 3)
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d", record["created"])
    # An older result's record, with its edits but no chain, is one generation.
    result.action["refit"] = json.dumps({"edits": [[1, 5, "bow"]]})
    assert refit.api.lineage(result.action) == [[[1, 5, "bow"]]]


def test_a_loop_of_sources_ends(refit, walking_rig):
    """refit_source pointers that loop (a file edited by hand) still give an original."""
    import bpy

    a, b = walking_rig.animation_data.action, bpy.data.actions.new("other")
    a["refit_source"], b["refit_source"] = b, a
    assert refit.api.original_action(a) == a and refit.api.original_action(b) == b


def test_unknown_options_are_named(refit, walking_rig):
    with pytest.raises(TypeError) as err:
        refit.api.edit_action(walking_rig, [], seeds=3, fast=True)
    assert str(err.value) == "unknown edit options: fast, seeds"


def test_the_missing_engine_and_its_missing_packages_are_told_apart(refit, walking_rig, monkeypatch):
    """No engine module in this build: a re-fit still works. The engine there but torch missing:
    install the dependencies. Both say it in words, and nothing changes."""
    import sys
    from importlib import import_module

    name = refit.package.__name__ + ".core.engine"
    core = import_module(refit.package.__name__ + ".core")
    before = snapshot(walking_rig)
    monkeypatch.delattr(core, "engine")
    monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(refit.api.MissingDependencyError) as err:
        refit.api.edit_action(walking_rig, [(1, 10, "wave")])
    assert str(err.value) == ("the editing engine is not installed/trained in this build of ReFit; an empty edit "
                              "list still re-fits the motion")
    monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(refit.api.MissingDependencyError) as err:
        refit.api._engine()
    assert str(err.value) == "the editing engine needs 'torch': install ReFit's dependencies from its preferences"
    assert snapshot(walking_rig) == before


def test_nla_in_the_way_is_refused_in_words(refit, walking_rig):
    """Tweak mode, or an unmuted strip that would move the rig too, is refused; a muted track
    with strips, or an empty track, is no obstacle."""
    import bpy

    anim, action = walking_rig.animation_data, walking_rig.animation_data.action
    empty = anim.nla_tracks.new()
    muted = anim.nla_tracks.new()
    muted.strips.new("old take", 1, bpy.data.actions.new("old take"))
    muted.mute = True
    refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12))
    muted.mute = False
    before = snapshot(walking_rig)
    with pytest.raises(ValueError) as err:
        refit.api.edit_action(walking_rig, [])
    assert str(err.value) == ("armature 'Armature' has active NLA strips; mute them (or bake the NLA into one "
                              "action) so the edited action is all that moves the rig")
    assert snapshot(walking_rig) == before and len(empty.strips) == 0
    anim.nla_tracks.remove(muted)
    anim.action = None
    anim.nla_tracks.new().strips.new("walk", 1, action)
    anim.use_tweak_mode = True
    assert anim.use_tweak_mode
    with pytest.raises(ValueError) as err:
        refit.api.edit_action(walking_rig, [], action=action)
    assert str(err.value) == "leave NLA tweak mode first: ReFit edits the active action"


def test_a_bone_map_that_is_no_map_of_names_is_refused_in_words(refit, walking_rig):
    from importlib import import_module

    rigmaps = import_module(refit.package.__name__ + ".core.rigmaps")
    for bad in (["Pelvis"], {"pelvis": 3}):
        with pytest.raises(rigmaps.RigMapError) as err:
            refit.api.detect_rig(walking_rig, bad)
        assert str(err.value) == f"bone_map must map keypoint names to bone names (text), got {bad!r}"
    detected = refit.api.detect_rig(walking_rig)
    custom = dict(detected.bones)
    del custom["left_knee"], custom["neck"]
    with pytest.raises(rigmaps.RigMapError) as err:
        refit.api.detect_rig(walking_rig, custom)
    lacking = [n for n in rigmaps.REQUIRED if n in ("left_knee", "neck")]
    assert str(err.value) == f"the rig map has no bone for {', '.join(lacking)}: pick them in the ReFit panel's Rig Map"
    assert refit.api.detect_rig(walking_rig, dict(detected.bones)).scheme == "Custom"
    assert refit.api.detect_rig(walking_rig, detected) == detected              # a RigMap, checked against the rig
    walking_rig.pose.bones["L_Knee"].name = "L_Shin"
    with pytest.raises(rigmaps.RigMapError, match="names bones this armature does not have: left_knee -> 'L_Knee'"):
        refit.api.detect_rig(walking_rig, detected)


def test_the_scenes_unit_scale_is_the_engines_metres(refit, walking_rig):
    """The keypoints go to the engine in metres: a scene whose unit is not the metre says so,
    and a rig far from a human's size in metres is refused in words."""
    import bpy

    units = bpy.context.scene.unit_settings
    units.scale_length = 0.5
    assert refit.api.prepare_edit(walking_rig, [], frame_range=(1, 12)).unit_scale == 0.5
    units.scale_length = 100.0
    with pytest.raises(ValueError) as err:
        refit.api.prepare_edit(walking_rig, [(5, 10, "wave")])
    assert str(err.value).startswith("the character is ") and str(err.value).endswith(
        " m tall in scene units; ReFit's engine works in metres: scale the rig (a BVH in centimetres imports "
        "at scale 0.01) or set Scene > Units > Unit Scale")


def test_an_engine_answer_of_another_shape_is_an_error(refit, walking_rig, stand_in_engine, monkeypatch):
    stand_in_engine.answer_with(monkeypatch, lambda m, joints: dict(unfaded=m.unfaded[:, :27]))
    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    with pytest.raises(RuntimeError) as err:
        job.solve()
    assert str(err.value) == "the engine returned keypoints of shape (48, 27, 3), expected (48, 28, 3)"


def test_understand_and_edit_load_the_weights_they_are_given(refit, walking_rig, stand_in_engine, monkeypatch,
                                                             tmp_path):
    loaded = []
    monkeypatch.setattr(refit.api, "_editor", lambda engine, weights=None: loaded.append(weights) or stand_in_engine)
    weights = tmp_path / "mine.safetensors"
    weights.write_bytes(b"")
    refit.api.understand(["wave"], weights=weights)
    refit.api.edit_action(walking_rig, [(5, 20, "wave")], weights=weights)
    assert loaded == [weights, weights]


def test_a_job_whose_armature_action_or_bones_went_away_writes_nothing(refit, walking_rig, stand_in_engine):
    import bpy

    job = refit.api.prepare_edit(walking_rig, [(5, 20, "raise the right hand")])
    job.solve()
    for bone in ("R_Elbow", "L_Knee"):
        walking_rig.pose.bones[bone].name = bone + " old"
    with pytest.raises(ValueError) as err:
        job.finish()
    assert str(err.value) == ("bones were removed or renamed while ReFit was working (L_Knee, R_Elbow); nothing "
                              "was written: run the edit again")
    names = sorted(bpy.data.actions.keys())
    bpy.data.actions.remove(bpy.data.actions["walk"])
    with pytest.raises(ValueError) as err:
        job.finish()
    assert str(err.value) == "the action 'walk' was deleted while ReFit was working; nothing was written"
    bpy.data.objects.remove(walking_rig)
    with pytest.raises(ValueError) as err:
        job.finish()
    assert str(err.value) == "the armature 'Armature' was deleted while ReFit was working; nothing was written"
    assert sorted(bpy.data.actions.keys()) == [n for n in names if n != "walk"]


def test_a_rig_in_centimetres_with_the_scenes_unit_scale_edits_in_metres(refit, walking_rig, stand_in_engine,
                                                                        monkeypatch):
    """The rig 100 times larger and Scene > Units > Unit Scale 0.01: the engine gets metres,
    the fit error is reported in real centimetres."""
    import bpy

    walking_rig.scale = (100.0, 100.0, 100.0)
    bpy.context.scene.unit_settings.scale_length = 0.01
    heights, plain = [], stand_in_engine.edit_motion

    def recording(joints, *args, **kwargs):
        heights.append(float(np.max(joints[..., 2])))
        return plain(joints, *args, **kwargs)

    monkeypatch.setattr(stand_in_engine, "edit_motion", recording)
    result = refit.api.edit_action(walking_rig, [(5, 20, "raise the right hand")])
    assert 1.2 < heights[0] < 2.5
    assert 0 < result.fit_error_cm < 5.0 and result.max_fit_error_cm < 50.0
