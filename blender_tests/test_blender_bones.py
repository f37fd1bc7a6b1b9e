"""Edits are right in the bones: measured on the rig, with the shipped model, through the add-on.

Parts the instruction does not name keep their local rotations (within 0.5 degrees), edited
bones do not flip (no frame step beyond the source's largest there plus 45 degrees), and a
planted foot stays planted (sliding on the rig's foot and toe bones at most the source's plus
2 points). scripts/benchmark_rigspace.py reports the same measures on six rigs.
"""

from importlib import import_module

import numpy as np
import pytest

from helpers import import_bvh


def _measure(refit, obj, source, result, edits):
    """The rig-space report (blender/measure.py) and which mapped body bones were kept."""
    measure = import_module(refit.package.__name__ + ".blender.measure")
    engine = import_module(refit.package.__name__ + ".core.engine")
    parts = import_module(refit.package.__name__ + ".core.parts")
    kp = import_module(refit.package.__name__ + ".core.keypoints")
    editor = engine.default_editor()

    def moves_of(text):
        return parts.read_instructions(editor.parts, editor.text, [text])[0][0]

    kept = [moves_of(text)[kp.KEYPOINT_INDEX[k]] == 0 for _, _, text in edits[:1] for k in kp.KEYPOINT_NAMES[:22]]
    return measure.edit_in_bones(obj, source, result, edits, moves_of), np.array(kept)


def test_an_arm_edit_keeps_every_other_bone_on_the_refit_body(refit, walking_rig):
    source = walking_rig.animation_data.action
    edits = [(10, 40, "raise the right hand higher")]
    result = refit.api.edit_action(walking_rig, edits)
    report, kept = _measure(refit, walking_rig, source, result.action, edits)
    assert kept.sum() >= 14                   # legs, spine, neck, head: the instruction names the arm
    assert report.kept_max_deg < 0.5, report.row()
    assert report.flips == 0, report.row()
    assert report.twist_max_deg < 20, report.row()
    assert report.sliding_result <= report.sliding_source + 0.02, report.row()


@pytest.mark.parametrize("text", ["raise the right hand higher", "walk like an old man"])
def test_edits_on_a_bandai_bvh_are_right_in_the_bones(refit, bandai_bvh, text):
    obj = import_bvh(bandai_bvh)
    source = obj.animation_data.action
    edits = [(20, 80, text)]
    result = refit.api.edit_action(obj, edits, frame_range=(1, 120))
    report, _ = _measure(refit, obj, source, result.action, edits)
    assert report.kept_max_deg < 0.5, report.row()
    assert report.flips == 0, report.row()
    assert report.twist_max_deg < 30, report.row()
    if text.startswith("raise"):   # the old man walks where the source stands: the feet must move
        assert report.sliding_result <= report.sliding_source + 0.02, report.row()


@pytest.mark.parametrize("text", ["walk like an old man", "walk sadly", "walk slower"])
def test_a_style_or_speed_edit_of_a_bandai_walk_keeps_its_feet_planted(refit, bandai_walk_bvh, text):
    """Foot sliding on the rig's foot and toe bones after the fit, for style and speed
    instructions: at most the source's plus 2 points (a foot swinging low, as an old man's does,
    is no slide; a foot down where the range fades out is held where the source has it; a
    speed re-times the source's own steps, and an old man's walk plays them at the elderly
    pace first; "walk sadly" has no pace, too few sad walks to say)."""
    obj = import_bvh(bandai_walk_bvh)
    source = obj.animation_data.action
    edits = [(20, 120, text)]
    result = refit.api.edit_action(obj, edits, frame_range=(1, 150), continue_path=True)
    report, _ = _measure(refit, obj, source, result.action, edits)
    assert report.sliding_result <= report.sliding_source + 0.02, report.row()
    assert report.kept_max_deg < 0.5 and report.flips == 0, report.row()
    retimed = [n for n in result.notes if "plays the original" in n]
    if text == "walk sadly":           # the network's own edit at the source's timing
        assert not retimed, result.notes
    else:                              # re-timed, slower, at the rate the note says
        assert len(retimed) == 1 and retimed[0].startswith(f"'{text}' over frames 20-120 plays the original 0."), \
            result.notes
        assert ("the pace of that style's real walks" in retimed[0]) == text.endswith("old man"), retimed
        assert not [w for w in result.warnings if "in step" in w], result.warnings


def test_a_faster_walk_on_a_cmu_rig_keeps_its_feet_planted(refit, cmu_walk_bvh):
    """A CMU walk on the iClone CC_Base rig, "walk faster" over frames 40-200 of 240: too few
    frames after the range to play it a whole stride ahead, so the walk runs on a stride at a
    time past the clip's end (retime.continued); the feet slide at most the source's plus 2
    points, and the range meets the source in step where it fades out (no warning)."""
    obj = import_bvh(cmu_walk_bvh)
    source = obj.animation_data.action
    edits = [(40, 200, "walk faster")]
    result = refit.api.edit_action(obj, edits, frame_range=(1, 240), continue_path=True)
    report, _ = _measure(refit, obj, source, result.action, edits)
    assert report.sliding_result <= report.sliding_source + 0.02, report.row()
    assert report.kept_max_deg < 0.5 and report.flips == 0, report.row()
    (note,) = [n for n in result.notes if "plays the original" in n]
    assert note.startswith("'walk faster' over frames 40-200 plays the original 1."), note
    assert not [w for w in result.warnings if "in step" in w], result.warnings


def test_the_same_motion_lifted_or_under_a_moved_parent_gets_the_same_edit(refit, walking_rig):
    """The engine edits relative to the clip's floor: an armature on a stage, or parented to
    a moved object, gets the edit it gets at Z = 0, moved with it (keypoints within 1 cm)."""
    import bpy

    from helpers import world_keypoints

    edits = [(10, 40, "raise the right hand higher")]
    source = walking_rig.animation_data.action
    here = world_keypoints(refit, walking_rig, refit.api.edit_action(walking_rig, edits, action=source).action)
    stage = bpy.data.objects.new("Stage", None)
    bpy.context.scene.collection.objects.link(stage)
    stage.location = (2.0, -1.0, 0.5)
    walking_rig.parent = stage
    bpy.context.view_layer.update()
    there = world_keypoints(refit, walking_rig, refit.api.edit_action(walking_rig, edits, action=source).action)
    assert np.abs(there - np.array([2.0, -1.0, 0.5]) - here).max() < 0.01


def test_the_speed_reference_reads_the_source_at_its_own_speed_as_the_report_does(refit, bandai_walk_bvh):
    """scripts/benchmark_rigspace.py --speed-reference: the source played at 1x is the rig
    report's own source figure, and each factor is measured over the span."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "benchmark_rigspace", Path(__file__).parents[1] / "scripts" / "benchmark_rigspace.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    obj = import_bvh(bandai_walk_bvh)
    source = obj.animation_data.action
    edits = [(20, 120, "walk slower")]
    report, _ = _measure(refit, obj, source, source, edits)
    shares = bench.retimed_sliding(obj, source, edits[0][:2])
    assert len(shares) == len(bench.SPEEDS) and all(0.0 <= s <= 1.0 for s in shares)
    assert shares[bench.SPEEDS.index(1.0)] == pytest.approx(report.sliding_source, abs=1e-12)
    assert report.sliding_source > 0.0 and max(shares) > min(shares)   # the walk slides a little, unevenly
