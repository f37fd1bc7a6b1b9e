"""The operators, headless: same results as the API, history, rig map, and clear reports on bad input."""

from __future__ import annotations

import numpy as np
import pytest

from helpers import TINY_CONFIG, build_refit_armature, fcurve_table, snapshot


def _add_edit(obj, first, last, text, enabled=True):
    edit = obj.refit.edits.add()
    edit.first, edit.last, edit.text, edit.enabled = first, last, text, enabled
    return edit


def test_operator_matches_api(refit, walking_rig):
    import bpy

    obj = walking_rig
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    assert bpy.ops.refit.edit_motion(refit_only=True) == {'FINISHED'}
    by_op = obj.animation_data.action
    assert by_op.name == "walk.refit" and obj.refit.source_action == source
    by_api = refit.api.edit_action(obj, [], action=source).action
    a, b = fcurve_table(refit, by_op, slot), fcurve_table(refit, by_api, slot)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_allclose(a[key], b[key], atol=1e-6, err_msg=str(key))


def test_edit_history_compare_refine_delete(refit, walking_rig, stand_in_engine):
    import bpy

    obj = walking_rig
    source = obj.animation_data.action
    _add_edit(obj, 10, 20, "raise the right arm")
    _add_edit(obj, 25, 30, "disabled edit", enabled=False)
    assert bpy.ops.refit.edit_motion(seed=3, guidance=2.0, sampler='ddim', foot_lock=False,
                                     keep_other_parts=False) == {'FINISHED'}
    (call,) = stand_in_engine.calls
    assert call["edits"] == [(9, 19, "raise the right arm")]
    assert (call["seed"], call["guidance"], call["sampler"], call["foot_lock"], call["keep_other_parts"]) == \
        (3, 2.0, "ddim", False, False)
    assert call["continue_path"] is True      # the panel's default: the rest of the action follows the edit
    settings = obj.refit
    assert len(settings.history) == 1
    first = settings.history[0]
    assert first.action == obj.animation_data.action and first.source == source
    assert first.summary == "10-20: raise the right arm" and first.fit_error_cm > 0

    # Compare switches to the source and back; Show Source assigns the untouched original.
    assert bpy.ops.refit.compare() == {'FINISHED'} and obj.animation_data.action == source
    assert bpy.ops.refit.compare() == {'FINISHED'} and obj.animation_data.action == first.action
    assert bpy.ops.refit.show_action(source=True) == {'FINISHED'} and obj.animation_data.action == source

    # Refine: the result becomes the source of the next edit.
    assert bpy.ops.refit.show_action(index=0) == {'FINISHED'}
    assert bpy.ops.refit.refine() == {'FINISHED'} and settings.source_action == first.action
    assert bpy.ops.refit.edit_motion() == {'FINISHED'}
    second = settings.history[1]
    assert second.source == first.action and second.action.name == "walk.refit2"   # the chain shows
    assert second.summary == "10-20: raise the right arm -> 10-20: raise the right arm"
    assert settings.history_index == 1
    # Show Source goes back to the original, not to the refined source.
    assert bpy.ops.refit.show_action(source=True) == {'FINISHED'} and obj.animation_data.action == source
    assert bpy.ops.refit.show_action(index=1) == {'FINISHED'}

    # A parent of another result is only deleted when confirmed; its child then points at its source.
    bpy.ops.refit.refine()      # walk.refit2 is the source now: walk.refit can be deleted
    with pytest.raises(RuntimeError, match="is the source of walk.refit2: confirm"):
        bpy.ops.refit.delete_result(index=0)
    assert bpy.ops.refit.delete_result(index=0, force=True) == {'FINISHED'}
    (second,) = settings.history
    assert "walk.refit" not in bpy.data.actions and second.source == source
    assert second.action["refit_source"] == source
    assert bpy.ops.refit.show_action(source=True) == {'FINISHED'} and obj.animation_data.action == source
    bpy.ops.refit.show_action(index=0)

    # A result that is the current source cannot be deleted; another can, action and all.
    settings.source_action = second.action
    with pytest.raises(RuntimeError, match="is the current source"):
        bpy.ops.refit.delete_result(index=0)
    settings.source_action = source
    name = second.action.name
    assert bpy.ops.refit.delete_result(index=0) == {'FINISHED'}
    assert name not in bpy.data.actions and len(settings.history) == 0
    assert obj.animation_data.action == source  # fell back to the deleted result's source


def test_clear_results_keeps_sources(refit, walking_rig, stand_in_engine):
    import bpy

    obj = walking_rig
    source = obj.animation_data.action
    _add_edit(obj, 10, 20, "raise the right arm")
    for _ in range(3):
        assert bpy.ops.refit.edit_motion() == {'FINISHED'}
    bpy.ops.refit.show_action(index=0)
    bpy.ops.refit.refine()
    assert bpy.ops.refit.edit_motion() == {'FINISHED'}       # made from result 0
    settings = obj.refit
    kept = settings.history[0].action
    assert bpy.ops.refit.clear_results() == {'FINISHED'}
    assert [h.action for h in settings.history] == [kept]     # the source and parent survives
    assert sorted(a.name for a in bpy.data.actions) == sorted([source.name, kept.name])


def test_replace_last_result_keeps_one_action_per_source(refit, walking_rig, stand_in_engine):
    import bpy

    obj = walking_rig
    _add_edit(obj, 10, 20, "raise the right arm")
    assert bpy.ops.refit.edit_motion() == {'FINISHED'}
    assert bpy.ops.refit.edit_motion(replace_last=True, seed=1) == {'FINISHED'}
    assert bpy.ops.refit.edit_motion(replace_last=True, seed=2) == {'FINISHED'}
    settings = obj.refit
    assert [h.action.name for h in settings.history] == ["walk.refit"]
    assert obj.animation_data.action.name == "walk.refit" and len(bpy.data.actions) == 2
    assert bpy.ops.refit.edit_motion() == {'FINISHED'}              # without it: another take
    assert [h.action.name for h in settings.history] == ["walk.refit", "walk.refit.001"]


def test_edit_motion_with_every_row_disabled_says_so(refit, walking_rig, stand_in_engine):
    import bpy

    _add_edit(walking_rig, 10, 20, "raise the right arm", enabled=False)
    with pytest.raises(RuntimeError, match="no edit is enabled: tick one"):
        bpy.ops.refit.edit_motion()
    assert not stand_in_engine.calls
    assert bpy.ops.refit.edit_motion(refit_only=True) == {'FINISHED'}


def test_show_source_before_any_edit_is_no_error(refit, walking_rig):
    import bpy

    action = walking_rig.animation_data.action
    assert bpy.ops.refit.show_action(source=True) == {'CANCELLED'}
    assert walking_rig.animation_data.action == action


def test_add_edit_uses_preview_or_scene_range(refit, walking_rig):
    import bpy

    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 250
    assert bpy.ops.refit.edit_add(text="wave") == {'FINISHED'}
    edit = walking_rig.refit.edits[0]
    assert (edit.first, edit.last, edit.text) == (1, 48, "wave")  # clamped to the action
    assert bpy.ops.refit.edit_remove() == {'FINISHED'} and len(walking_rig.refit.edits) == 0
    scene.use_preview_range = True
    scene.frame_preview_start, scene.frame_preview_end = 12, 30
    rows = []
    for _ in range(3):   # "+" again offers frames no row has: after the last row, then the gap before
        assert bpy.ops.refit.edit_add() == {'FINISHED'}
        rows.append((walking_rig.refit.edits[-1].first, walking_rig.refit.edits[-1].last))
    assert rows == [(12, 30), (31, 48), (1, 11)] and walking_rig.refit.edit_index == 2
    with pytest.raises(RuntimeError, match="every frame of the action already has an edit row"):
        bpy.ops.refit.edit_add()
    walking_rig.refit.edits.clear()
    scene.frame_preview_start, scene.frame_preview_end = 300, 320     # outside the action's 1-48
    assert bpy.ops.refit.edit_add() == {'FINISHED'}
    assert (walking_rig.refit.edits[0].first, walking_rig.refit.edits[0].last) == (1, 48)


def test_rig_map_detect_and_custom(refit, walking_rig):
    import bpy

    obj = walking_rig
    assert bpy.ops.refit.detect_rig_map() == {'FINISHED'}
    settings = obj.refit
    assert settings.rig_scheme == "ReFit body" and not settings.rig_error
    assert len(settings.rig_bones) == 28
    assert settings.rig_bones["right_wrist"].bone == "R_Wrist"
    assert "left_eye" in settings.rig_synthesized
    settings.rig_bones["right_wrist"].bone = ""
    assert settings.rig_scheme == "Custom"  # a bone picked by hand: the stored map is used from now on
    with pytest.raises(RuntimeError, match="the rig map has no bone for right_wrist"):
        bpy.ops.refit.use_custom_rig_map()
    before = snapshot(obj)
    with pytest.raises(RuntimeError, match="the rig map has no bone for right_wrist"):
        bpy.ops.refit.edit_motion(refit_only=True)
    assert snapshot(obj) == before
    settings.rig_bones["right_wrist"].bone = "R_Wrist"
    assert bpy.ops.refit.use_custom_rig_map() == {'FINISHED'} and not settings.rig_error
    assert bpy.ops.refit.clear_rig_map() == {'FINISHED'} and not settings.rig_bones


def test_detect_on_a_rig_with_one_renamed_bone_keeps_what_matched(refit, walking_rig):
    """Detect fills every slot that matched and leaves only the missing one empty, marked."""
    import bpy

    obj = walking_rig
    obj.pose.bones["R_Knee"].name = "KneeR_renamed"
    assert bpy.ops.refit.detect_rig_map() == {'FINISHED'}
    slots = obj.refit.rig_bones
    assert slots["right_knee"].bone == "" and slots["right_knee"].required
    assert slots["right_wrist"].bone == "R_Wrist" and slots["left_knee"].bone == "L_Knee"
    assert sum(bool(s.bone) for s in slots) == 21 and "right_knee" in obj.refit.rig_error
    slots["right_knee"].bone = "KneeR_renamed"
    assert bpy.ops.refit.use_custom_rig_map() == {'FINISHED'} and not obj.refit.rig_error


def test_a_bone_used_twice_is_named():
    from refit_addon.core.rigmaps import RigMapError, detect_rig_map, rig_map_from_dict
    from refit_addon.core.skeleton import REFIT_BONE_NAMES

    bones = dict(detect_rig_map(REFIT_BONE_NAMES).bones)
    bones["left_wrist"] = bones["right_wrist"]
    with pytest.raises(RigMapError, match="uses one bone for two keypoints: 'R_Wrist' for left_wrist and right_wrist"):
        rig_map_from_dict("Custom", bones, REFIT_BONE_NAMES)


def test_edit_motion_says_when_other_selected_armatures_were_not_edited(refit, walking_rig, stand_in_engine, capfd):
    import bpy

    other = build_refit_armature(refit, "Second")
    walking_rig.select_set(True)
    other.select_set(True)
    bpy.context.view_layer.objects.active = walking_rig
    _add_edit(walking_rig, 10, 20, "raise the right arm")
    capfd.readouterr()
    assert bpy.ops.refit.edit_motion() == {'FINISHED'}
    out = capfd.readouterr().out
    assert "ReFit edited only the active armature 'Armature'; also selected and not edited: Second" in out


def _mesh_active():
    import bpy

    obj = bpy.data.objects.new("Cube", bpy.data.meshes.new("Cube"))
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    return obj


def test_reports_without_an_armature(refit):
    import bpy

    with pytest.raises(RuntimeError, match="select an armature"):
        bpy.ops.refit.edit_motion()
    _mesh_active()
    with pytest.raises(RuntimeError, match="ReFit edits an armature, but 'Cube' is a mesh"):
        bpy.ops.refit.edit_motion()
    with pytest.raises(RuntimeError, match="no object named 'Nope'"):
        bpy.ops.refit.edit_motion(armature="Nope")
    assert not bpy.data.actions


def test_reports_without_an_action(refit):
    import bpy

    obj = build_refit_armature(refit)
    with pytest.raises(RuntimeError, match="has no action to edit"):
        bpy.ops.refit.edit_motion()
    assert not bpy.data.actions and obj.animation_data is None


@pytest.mark.parametrize("edits, message", [
    ([(5, 10, "")], "has no instruction"),
    ([(40, 70, "wave")], "outside the action's frames 1-48"),
    ([(5, 20, "wave"), (15, 30, "bow")], "overlap"),
])
def test_reports_bad_edits(refit, walking_rig, stand_in_engine, edits, message):
    import bpy

    for edit in edits:
        _add_edit(walking_rig, *edit)
    before = snapshot(walking_rig)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.refit.edit_motion()
    assert snapshot(walking_rig) == before and not walking_rig.refit.history
    assert not stand_in_engine.calls


def test_reports_missing_dependencies(refit, walking_rig, monkeypatch):
    import bpy

    monkeypatch.setattr(refit.deps, "missing", lambda edit=True: ["torch==2.13.0"])
    before = snapshot(walking_rig)
    with pytest.raises(RuntimeError, match="packages are missing: torch==2.13.0.*Install Dependencies"):
        bpy.ops.refit.edit_motion(refit_only=True)
    assert snapshot(walking_rig) == before


def test_operator_edits_an_armature_by_name(refit, walking_rig):
    """Scriptable with explicit arguments: the armature need not be active."""
    import bpy

    _mesh_active()
    assert bpy.ops.refit.edit_add(armature=walking_rig.name, text="wave") == {'FINISHED'}
    assert walking_rig.refit.edits[0].text == "wave"


def test_undo_or_untouched_original(refit, walking_rig):
    """Undo needs a window (ed.undo's poll fails headless): check what undo relies on instead,
    that the original action is untouched and can be assigned back."""
    import bpy

    obj = walking_rig
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    before = fcurve_table(refit, source, slot)
    bpy.ops.ed.undo_push(message="before ReFit")
    assert bpy.ops.refit.edit_motion(refit_only=True) == {'FINISHED'}
    if bpy.ops.ed.undo.poll():
        bpy.ops.ed.undo()
        assert bpy.data.objects[obj.name].animation_data.action.name == source.name
        return
    after = fcurve_table(refit, source, slot)
    assert after.keys() == before.keys()
    for key in before:
        np.testing.assert_array_equal(after[key], before[key])
    assert bpy.ops.refit.show_action(source=True) == {'FINISHED'}
    assert obj.animation_data.action == source and refit.compat.slot_identifier(obj) == slot


def test_edit_motion_end_to_end_with_the_real_engine(refit, walking_rig, tmp_path, monkeypatch):
    """The real engine code (a tiny random model in the shipped format): plumbing, not quality."""
    import bpy
    from importlib import import_module

    torch = pytest.importorskip("torch")
    pkg = refit.package.__name__
    engine = import_module(pkg + ".core.engine")
    model = import_module(pkg + ".core.model")
    canonical = import_module(pkg + ".core.canonical")
    diffusion = import_module(pkg + ".core.diffusion")
    torch.manual_seed(0)
    cfg = model.DenoiserConfig(**TINY_CONFIG)
    path = tmp_path / "tiny.safetensors"
    stats = canonical.NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
    engine.save_editor(path, model.MotionDenoiser(cfg), model.BodyPartCoordinator(cfg), stats,
                       diffusion.SchedulerConfig(), window=16, context=2, fp16=False)
    editor = engine.Editor(path)
    monkeypatch.setattr(engine, "default_editor", lambda path=None: editor)

    obj = walking_rig
    source = obj.animation_data.action
    slot = refit.compat.slot_identifier(obj)
    _add_edit(obj, 12, 30, "raise the right hand higher")
    assert bpy.ops.refit.edit_motion(sampler='ddim', seed=1) == {'FINISHED'}
    result = obj.animation_data.action
    assert result.name == "walk.refit" and obj.refit.history[0].action == result
    src, new = fcurve_table(refit, source, slot), fcurve_table(refit, result, slot)
    for key, co in src.items():
        outside = (co[:, 0] < 12) | (co[:, 0] > 30)
        out = new[key]
        np.testing.assert_array_equal(out[(out[:, 0] < 12) | (out[:, 0] > 30)], co[outside], err_msg=str(key))
    assert any(not np.array_equal(new[k], src[k]) for k in src)


class _ModalHarness:
    """Drives Edit Motion's modal methods as Blender's event loop would (headless Blender has no
    window to run a real modal handler): a worker thread, TIMER events, an Esc press."""

    def __init__(self, refit, obj):
        import threading
        import types

        import bpy

        props = bpy.ops.refit.edit_motion.get_rna_type().properties
        methods = {k: v for k, v in vars(refit.ops.REFIT_OT_edit_motion).items() if callable(v)}
        self.op = type("EditMotion", (), methods)()
        self.op.reports = []
        self.op.report = lambda kind, msg: self.op.reports.append((set(kind), msg))
        self.op.armature = ""
        for name in ("seed", "guidance", "sampler", "foot_lock", "keep_other_parts", "continue_path", "allow_travel",
                     "style_pace", "replace_last", "refit_only"):
            setattr(self.op, name, props[name].default)
        wm = bpy.context.window_manager
        self.removed = []
        fake_wm = types.SimpleNamespace(refit_job=wm.refit_job, windows=[],
                                        event_timer_remove=self.removed.append)
        self.context = types.SimpleNamespace(window_manager=fake_wm, active_object=obj,
                                             workspace=types.SimpleNamespace(status_text_set=lambda text: None))
        # What invoke() does before it hands over to Blender's event loop:
        self.op._job = self.op._prepare(obj)
        self.op._error = None
        self.op._timer = object()
        self.op._thread = threading.Thread(target=self.op._solve, daemon=True)
        wm.refit_job.running = True

    def event(self, kind, value='NOTHING'):
        import types

        return self.op.modal(self.context, types.SimpleNamespace(type=kind, value=value))


def test_modal_edit_polls_the_worker_and_finishes(refit, walking_rig, stand_in_engine):
    _add_edit(walking_rig, 10, 20, "raise the right arm")
    harness = _ModalHarness(refit, walking_rig)
    before = snapshot(walking_rig)
    assert harness.event('MOUSEMOVE') == {'PASS_THROUGH'}
    harness.op._thread.start()
    result = {'PASS_THROUGH'}
    while result == {'PASS_THROUGH'}:
        harness.op._thread.join(0.05)
        assert snapshot(walking_rig) == before or not harness.op._thread.is_alive()
        result = harness.event('TIMER')
    assert result == {'FINISHED'}, harness.op.reports
    assert walking_rig.animation_data.action.name == "walk.refit" and len(walking_rig.refit.history) == 1
    assert harness.removed == [harness.op._timer]
    import bpy

    assert not bpy.context.window_manager.refit_job.running


def test_modal_edit_cancels_with_escape(refit, walking_rig, stand_in_engine):
    _add_edit(walking_rig, 10, 20, "raise the right arm")
    harness = _ModalHarness(refit, walking_rig)
    before = snapshot(walking_rig)
    harness.op._thread.start()
    assert harness.event('ESC', 'PRESS') == {'RUNNING_MODAL'}     # asked to stop: waits for the worker
    assert harness.op._job.cancelled and not harness.op.reports
    harness.op._thread.join(60)
    assert harness.event('TIMER', 'NOTHING') == {'CANCELLED'}      # stopped: now it says so
    assert harness.op._error is None  # the worker stopped on the cancel flag
    assert ({'WARNING'}, "ReFit edit cancelled: nothing was changed") in harness.op.reports
    assert snapshot(walking_rig) == before and not walking_rig.refit.history
