"""The pose fit from the source and the engine's floor, measured in rig space (no bpy).

An edit is right when the bones are: parts the instruction does not name keep their local
rotations, a bone's twist and the direction of a bone whose tail is no keypoint follow the
source, nothing flips, and the same motion at any height gets the same edit.
"""

import numpy as np
import pytest

from refit_addon.core import keypoints as kp
from refit_addon.core import rigspace
from refit_addon.core.posefit import SourcePose, fade_to_source, fit_pose, source_start
from refit_addon.core.procedural import walk, walk_keypoints
from refit_addon.core.rigmaps import refit_keypoint_rig
from refit_addon.core.rotations import axis_angle_to_matrix
from refit_addon.core.skeleton import forward_kinematics, refit_body

RIG = refit_keypoint_rig()          # rest rotations are identity: world deltas are world rotations
JOINT_KEYPOINTS = [kp.KEYPOINT_INDEX[n] for n in RIG.joint_names]


def _source(n_frames=40, seed=0):
    """A walk whose feet and wrists are turned about their own bones (what no keypoint shows)."""
    skel = refit_body()
    local, root = walk(n_frames)
    rng = np.random.default_rng(seed)
    for name in ("L_Foot", "R_Foot", "L_Wrist", "R_Wrist"):
        local[:, skel.index(name)] = local[:, skel.index(name)] @ axis_angle_to_matrix(
            rng.normal(0, 0.5, 3))[None]
    g, p = forward_kinematics(skel, local, root)
    return RIG.keypoints_from_world(g, p, skel.names), g, p[:, 0]


def _raise_right_arm(joints, angle=1.0):
    """The right arm's keypoints swung up about the shoulder (a raise the network might make)."""
    out = joints.copy()
    arm = [kp.KEYPOINT_INDEX[n] for n in ("right_elbow", "right_wrist", "right_index1", "right_ring1")]
    pivot = joints[:, kp.KEYPOINT_INDEX["right_shoulder"], None]
    turn = axis_angle_to_matrix(np.array([0.0, -angle, 0.0]))     # about -Y: the right arm (-X) goes up
    out[:, arm] = pivot + (joints[:, arm] - pivot) @ turn.T
    return out


def _local(deltas):
    parents = RIG.parents.clip(min=0)
    return np.where((RIG.parents < 0)[:, None, None], deltas, np.swapaxes(deltas[:, parents], -1, -2) @ deltas)


def test_the_fit_from_the_source_starts_on_the_source():
    targets, g, root = _source()
    source = SourcePose(g, root, np.zeros(g.shape[:2], bool))
    start, start_root = source_start(RIG, targets, source)
    assert rigspace.angle_deg(start, g).max() < 1e-3
    fit = fit_pose(RIG, targets, source=source)
    assert fit.error.max() < 0.002
    with pytest.raises(ValueError, match="source pose must be"):
        fit_pose(RIG, targets, source=SourcePose(g[:, :5], root, source.keep))


def test_kept_parts_keep_their_local_rotations_and_the_edited_arm_follows():
    targets, g, root = _source()
    raised = _raise_right_arm(targets)
    keep = np.tile(kp.part_mask("right_arm")[JOINT_KEYPOINTS] == 0, (len(g), 1))
    fit = fit_pose(RIG, raised, source=SourcePose(g, root, keep))
    angle = rigspace.angle_deg(_local(fit.deltas), _local(g))               # (T, J)
    assert angle[keep].max() < 0.05, f"a kept bone turned {angle[keep].max():.3f} degrees"
    assert np.abs(fit.root - root).max() < 1e-5
    wrist = kp.KEYPOINT_INDEX["right_wrist"]
    assert np.linalg.norm(fit.keypoints[:, wrist] - raised[:, wrist], axis=-1).max() < 0.02
    assert angle[~keep].max() > 30                                          # the arm did go up


def test_bones_no_keypoint_pins_keep_the_sources_turn():
    """Toes (no keypoint past the ball) and the hands' twist stay the source's when the arm is
    raised and every joint is free to move; the MLP start left them anywhere."""
    targets, g, root = _source(seed=3)
    raised = _raise_right_arm(targets)
    fit = fit_pose(RIG, raised, source=SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    local, src = _local(fit.deltas), _local(g)
    for name in ("left_foot", "right_foot"):
        j = RIG.joint_names.index(name)
        assert rigspace.angle_deg(local[:, j], src[:, j]).max() < 1.0, name
    j = RIG.joint_names.index("right_wrist")
    axis = RIG.rest_positions[j] - RIG.rest_positions[RIG.parents[j]]
    twist = rigspace.twist_deg(np.swapaxes(src[:, j], -1, -2) @ local[:, j], np.tile(axis / np.linalg.norm(axis), (len(g), 1)))
    assert twist.max() < 5.0
    assert rigspace.flips(src, local, np.ones(len(g), bool)).sum() == 0


def test_an_arm_swung_past_180_degrees_does_not_flip():
    """From hanging to overhead the smallest turn has no stable axis; steps stay smooth."""
    targets, g, root = _source(n_frames=60)
    ramp = np.linspace(0.0, 3.0, len(g))            # radians: past straight up
    raised = np.stack([_raise_right_arm(targets[t:t + 1], a)[0] for t, a in enumerate(ramp)])
    fit = fit_pose(RIG, raised, source=SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    steps = rigspace.step_deg(_local(fit.deltas))
    assert steps.max() < 45, f"a bone turned {steps.max():.0f} degrees in one frame"


def test_a_fade_turns_bones_from_the_source_to_the_fit():
    targets, g, root = _source()
    source = SourcePose(g, root, np.zeros(g.shape[:2], bool))
    fit = fit_pose(RIG, _raise_right_arm(targets), source=source)
    weight = np.linspace(0.0, 1.0, len(g))
    deltas, faded_root = fade_to_source(RIG, fit.deltas, fit.root, source, weight)
    assert rigspace.angle_deg(deltas[0], g[0]).max() < 1e-4
    assert rigspace.angle_deg(deltas[-1], fit.deltas[-1]).max() < 0.1      # float32 fit, float64 blend
    np.testing.assert_allclose(faded_root[[0, -1]], [root[0], fit.root[-1]], atol=1e-9)
    shoulder = RIG.joint_names.index("right_shoulder")
    turned = rigspace.angle_deg(_local(deltas)[:, shoulder], _local(g)[:, shoulder])
    assert np.all(np.diff(turned) > -1e-6)          # monotone: no pass through another pose


def test_rig_space_measures():
    rest = np.tile(np.eye(3), (5, 1, 1, 1))
    turned = axis_angle_to_matrix(np.array([[0.0, np.radians(30), 0.0]]))[None].repeat(5, 0)
    assert rigspace.angle_deg(rest, turned).round(6).tolist() == [[30.0]] * 5
    assert rigspace.twist_deg(turned[:, 0], np.array([0.0, 1.0, 0.0])).round(6).tolist() == [30.0] * 5
    assert rigspace.twist_deg(turned[:, 0], np.array([1.0, 0.0, 0.0])).max() < 1e-9
    flipped = turned.copy()
    flipped[2] = axis_angle_to_matrix(np.array([[np.pi, 0.0, 0.0]]))
    assert rigspace.flips(rest, flipped, np.ones(5, bool)).tolist() == [2]    # into it and out of it
    feet = np.zeros((20, 1, 3))
    feet[:, 0, 0] = np.arange(20) * 0.05             # 1.5 m/s at 30 fps, on the ground
    assert rigspace.foot_sliding(feet, 30.0, 0.0) == 1.0
    feet[:, 0, 2] = 0.2                              # in the air
    assert rigspace.foot_sliding(feet, 30.0, 0.0) == 0.0


def test_foot_sliding_in_a_range_reads_a_swing_that_began_before_it():
    """A range that begins as a low swing lands: cut to the range, the swing's end looks like
    a foot sliding on the ground; read on the whole motion it is the swing it is."""
    feet = np.zeros((30, 1, 3))
    feet[:14, 0, 0] = np.arange(14) * 0.05           # 1.5 m/s at 30 fps ...
    feet[14:, 0, 0] = feet[13, 0, 0] + 0.01          # ... slowing to a plant
    feet[3:10, 0, 2] = 0.1                           # lifted mid-swing, low as it lands
    within = np.arange(30) >= 10
    assert rigspace.foot_sliding(feet[10:], 30.0, 0.0) > 0.1
    assert rigspace.foot_sliding(feet, 30.0, 0.0, within) == 0.0
    feet[14:, 0, 0] = feet[13, 0, 0] + np.arange(16) * 0.05    # it lands and slides on
    assert rigspace.foot_sliding(feet, 30.0, 0.0, within) > 0.5


@pytest.fixture(scope="module")
def editor(tiny_editor):
    """A tiny random editing model: the floor is the engine's business, not the model's."""
    return tiny_editor


@pytest.mark.parametrize("height", [10.0, 0.5, -0.5, -3.0])
def test_the_engine_edits_relative_to_the_clips_floor(editor, height):
    """The same walk on a stage or under the floor gets the same edit, shifted."""
    joints = walk_keypoints(60, fps=30.0).astype(np.float32)
    edits = [(10, 50, "raise the right hand higher")]
    here = editor.edit_motion(joints, 30.0, edits, sampler="ddim")
    up = np.array([0.0, 0.0, height], np.float32)
    there = editor.edit_motion(joints + up, 30.0, edits, sampler="ddim")
    assert np.abs(there.joints - up - here.joints).max() < 0.01
    np.testing.assert_array_equal(there.moves, here.moves)


def test_the_engine_says_which_keypoints_took_the_edit(editor):
    joints = walk_keypoints(60, fps=30.0).astype(np.float32)
    out = editor.edit_motion(joints, 30.0, [(10, 50, "raise the right hand higher")], sampler="ddim")
    assert out.moves.shape == (60, 28) and out.weight.shape == (60,)
    assert np.all(out.moves[:10] == 0) and np.all(out.moves[51:] == 0) and np.all(out.weight[:10] == 0)
    i = kp.KEYPOINT_INDEX
    assert np.all(out.moves[20:40, i["right_wrist"]] == 1)
    assert np.all(out.moves[:, i["left_knee"]] == 0)
    held = out.moves == 0
    np.testing.assert_array_equal(out.unfaded[held], joints[held])
    np.testing.assert_allclose(out.joints, joints + out.weight[:, None, None] * (out.unfaded - joints), atol=1e-5)


def test_a_keypoint_that_jumps_for_a_frame_does_not_flip_the_bone():
    """An edited forearm that points the other way for one frame (a glitch of the keypoints)
    turns the bone no more than the source's largest step plus 45 degrees."""
    targets, g, root = _source(n_frames=40)
    raised = _raise_right_arm(targets, 1.2)
    i = kp.KEYPOINT_INDEX
    hand = [i[n] for n in ("right_wrist", "right_index1", "right_ring1")]
    elbow = raised[20, i["right_elbow"]]
    raised[20, hand] = 2 * elbow - raised[20, hand]            # frame 20: the forearm reversed
    fit = fit_pose(RIG, raised, source=SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    assert rigspace.flips(_local(g), _local(fit.deltas), np.ones(len(g), bool)).sum() == 0


def test_a_large_step_that_stays_is_followed_at_once():
    """The start's step limit cuts glitches, not motion: an edit that turns the arm far in one
    frame and stays there (a range's first frame, a fast dance) is reached on that frame; the
    one-frame reversal above is still cut."""
    targets, g, root = _source(n_frames=40)
    raised = targets.copy()
    raised[20:] = _raise_right_arm(targets, 2.4)[20:]                 # from frame 20 on: 137 degrees up
    fit = fit_pose(RIG, raised, source=SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    wrist = kp.KEYPOINT_INDEX["right_wrist"]
    assert fit.error[20:, wrist].max() < 0.02


def test_the_written_pose_never_snaps():
    """After the fit and the fade, no free bone turns more in a frame than the source's largest
    step plus MAX_MOTION_STEP (under the flip measure's 45 degrees); kept bones and the other
    frames are untouched."""
    from refit_addon.core.posefit import MAX_MOTION_STEP, without_snaps

    targets, g, root = _source(n_frames=40)
    deltas = np.array(g, dtype=np.float64)
    elbow = RIG.joint_names.index("right_elbow")
    snapped = deltas.copy()
    snapped[25:, elbow] = axis_angle_to_matrix(np.array([0.0, 0.0, 2.0])) @ deltas[25:, elbow]   # 115 degrees at once
    free = np.zeros(g.shape[:2], bool)
    free[:, elbow] = True
    out = without_snaps(RIG, snapped, SourcePose(deltas, root, ~free))
    src_steps = rigspace.step_deg(_local(deltas))[:, elbow].max()
    assert rigspace.step_deg(_local(out))[:, elbow].max() <= src_steps + np.degrees(MAX_MOTION_STEP) + 1e-6
    np.testing.assert_allclose(out[:25], snapped[:25], atol=1e-9)
    others = [j for j in range(RIG.num_joints) if RIG.parents[j] != elbow and j != elbow]
    np.testing.assert_allclose(_local(out)[:, others], _local(snapped)[:, others], atol=1e-9)


def test_a_joint_with_several_children_starts_turned_as_they_are():
    """The pelvis and the upper spine are fitted onto all their children at once (least squares):
    the whole body turned 30 degrees about the pelvis starts turned by exactly that."""
    targets, g, root = _source()
    turn = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(30)]))
    pelvis = targets[:, :1]
    start, _ = source_start(RIG, pelvis + (targets - pelvis) @ turn.T, SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    np.testing.assert_allclose(start, turn @ g, atol=1e-9)


def test_a_one_frame_jump_of_the_targets_is_cut_in_each_bones_own_frame():
    """The right arm's keypoints jump 60 degrees about the shoulder for one frame: in the start
    no arm bone's own (local) rotation steps past the source's largest step there + 20 degrees,
    and the frames before the jump are the source's."""
    from refit_addon.core.posefit import MAX_EXTRA_STEP

    targets, g, root = _source()
    jumped = targets.copy()
    jumped[20] = _raise_right_arm(targets[20:21], angle=np.radians(60))[0]
    start, _ = source_start(RIG, jumped, SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    local, src = _local(start), _local(g)
    for name in ("right_collar", "right_shoulder", "right_elbow", "right_wrist"):
        k = RIG.joint_names.index(name)
        limit = rigspace.angle_deg(src[:-1, k], src[1:, k]).max() + np.degrees(MAX_EXTRA_STEP)
        assert rigspace.angle_deg(local[:-1, k], local[1:, k]).max() < limit + 1.0, name
    shoulder = RIG.joint_names.index("right_shoulder")
    assert rigspace.angle_deg(local[20, shoulder], src[20, shoulder]) > 15     # it did follow the jump, cut short
    np.testing.assert_allclose(start[:20], g[:20], atol=1e-9)
    # The same for the root: the whole body turned 60 degrees about the pelvis for one frame.
    turn = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(60)]))
    jumped = targets.copy()
    jumped[20] = targets[20, :1] + (targets[20] - targets[20, :1]) @ turn.T
    start, _ = source_start(RIG, jumped, SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    limit = rigspace.angle_deg(g[:-1, 0], g[1:, 0]).max() + np.degrees(MAX_EXTRA_STEP)
    assert 15 < rigspace.angle_deg(start[:-1, 0], start[1:, 0]).max() < limit + 1.0


@pytest.mark.parametrize("spun, axis, pivot, moved, joint", [
    ("R_Shoulder", 0, "right_elbow", ("right_wrist", "right_index1", "right_ring1"), "right_elbow"),
    ("Pelvis", 2, "left_hip", ("left_knee", "left_ankle", "left_foot"), "left_hip"),
], ids=["elbow under a twisting upper arm", "hip under a spinning pelvis"])
def test_a_jump_is_judged_in_the_bones_own_frame_while_its_parent_turns_fast(spun, axis, pivot, moved, joint):
    """The parent turns 25 degrees a frame in the source (its child's world rotation turns as
    fast), and the child's keypoints jump 40 degrees about it for one frame: the child's own
    step is cut to its source's largest + 20, and the parent's turn goes on untouched."""
    from refit_addon.core.posefit import MAX_EXTRA_STEP

    skel = refit_body()
    local, root = walk(40)
    spin = np.zeros((40, 3))
    spin[:, axis] = np.radians(25) * np.arange(40)
    local[:, skel.index(spun)] = local[:, skel.index(spun)] @ axis_angle_to_matrix(spin)
    g, p = forward_kinematics(skel, local, root)
    targets = RIG.keypoints_from_world(g, p, skel.names)
    at, ends = kp.KEYPOINT_INDEX[pivot], [kp.KEYPOINT_INDEX[n] for n in moved]
    jumped = targets.copy()
    jumped[20, ends] = targets[20, at] + (targets[20, ends] - targets[20, at]) @ axis_angle_to_matrix(
        np.array([np.radians(40), 0.0, 0.0])).T
    start, _ = source_start(RIG, jumped, SourcePose(g, p[:, 0], np.zeros(g.shape[:2], bool)))
    j = RIG.joint_names.index(joint)
    mine, src = _local(start)[:, j], _local(g)[:, j]
    limit = rigspace.angle_deg(src[:-1], src[1:]).max() + np.degrees(MAX_EXTRA_STEP)
    assert rigspace.angle_deg(mine[:-1], mine[1:]).max() < limit + 1.0
    assert rigspace.angle_deg(mine[20], src[20]) > 10                        # the jump was followed, cut short
    parent = RIG.parents[j]
    np.testing.assert_allclose(start[:, parent], g[:, parent], atol=1e-9)


def test_smoothness_reaches_the_fit_from_the_source():
    """Targets that shake by a centimetre from frame to frame: the smoothness term (on the
    residual's jerk) leaves the fitted keypoints shaking less than a fit without it."""
    targets, g, root = _source()
    shaken = targets + np.random.default_rng(4).normal(scale=0.01, size=targets.shape)
    source = SourcePose(g, root, np.zeros(g.shape[:2], bool))
    jerk = lambda x: np.abs(x[2:] - 2 * x[1:-1] + x[:-2]).mean()  # noqa: E731
    smooth = fit_pose(RIG, shaken, source=source, smoothness=1.0, steps=80)
    plain = fit_pose(RIG, shaken, source=source, smoothness=0.0, steps=80)
    assert jerk(smooth.keypoints) < 0.9 * jerk(plain.keypoints)


def test_a_jump_that_lasts_three_frames_is_a_glitch_and_four_is_motion():
    """The start cuts a step past the limit only when the bone comes back within GLITCH_FRAMES."""
    from refit_addon.core.posefit import GLITCH_FRAMES, _limited

    assert GLITCH_FRAMES == 3
    still = np.broadcast_to(np.eye(3), (12, 3, 3)).copy()
    away = axis_angle_to_matrix(np.array([np.radians(60), 0.0, 0.0]))
    free = np.ones(12, bool)
    for frames, cut in ((3, True), (4, False)):
        local = still.copy()
        local[4:4 + frames] = away
        out = _limited(local, still, free, np.radians(20), glitches_only=True)
        assert (rigspace.angle_deg(out[4], away) > 30) == cut, frames


def test_planted_feet_count_more_in_the_fit():
    """_planted_weight: PLANTED_WEIGHT on the ankle and ball of a foot whose ball is within
    CONTACT_MARGIN of the floor, 1 elsewhere; no floor, no weights."""
    import torch

    from refit_addon.core.feet import CONTACT_MARGIN, FEET
    from refit_addon.core.posefit import PLANTED_WEIGHT, _planted_weight

    (l_ball, l_ankle), (r_ball, r_ankle) = FEET
    target = torch.ones(3, kp.NUM_KEYPOINTS, 3)
    target[:, [l_ball, r_ball], 2] = torch.tensor([[0.0, 0.5], [CONTACT_MARGIN - 0.001, CONTACT_MARGIN + 0.001],
                                                   [0.5, 0.0]])
    weight = _planted_weight(target, floor=0.0)
    expected = torch.ones(3, kp.NUM_KEYPOINTS)
    expected[0, [l_ball, l_ankle]] = expected[1, [l_ball, l_ankle]] = expected[2, [r_ball, r_ankle]] = PLANTED_WEIGHT
    torch.testing.assert_close(weight, expected)
    assert _planted_weight(target, floor=None) is None


def test_a_cut_step_ends_the_limit_away_from_the_frame_before():
    """A bone turning 10 degrees a frame (its source's pace) jumps 70 degrees for one frame:
    that frame is put 30 degrees (the source's step + 20) from the one before, towards the jump."""
    from refit_addon.core.posefit import _limited

    steady = axis_angle_to_matrix(np.c_[np.radians(10) * np.arange(12), np.zeros((12, 2))])
    local = steady.copy()
    local[5] = steady[5] @ axis_angle_to_matrix(np.array([0.0, np.radians(70), 0.0]))
    out = _limited(local, steady, np.ones(12, bool), np.radians(20), glitches_only=True)
    assert rigspace.angle_deg(out[4], out[5]) == pytest.approx(30.0, abs=0.01)
    assert rigspace.angle_deg(out[5], local[5]) < rigspace.angle_deg(out[4], local[5])
    np.testing.assert_allclose(out[:5], steady[:5], atol=1e-9)


def test_a_bone_swung_near_half_a_turn_goes_on_from_the_frame_before():
    """The forearm's target points 170 degrees from its source direction, the axis of that turn
    circling 20 degrees a frame: the smallest turn from the source would twist the forearm
    by tens of degrees a frame; from the frame before it moves as little as its direction does.
    The same facing four ways."""
    for heading in range(4):
        _swung_near_half_a_turn(axis_angle_to_matrix(np.array([0.0, 0.0, heading * np.pi / 2])))


def _forearm_swung(angles, facing=np.eye(3)):
    """A still pose, ``facing`` turned, whose right forearm's target is turned ``angles`` (T,)
    radians from its source direction about an axis circling 20 degrees a frame; -> the targets,
    the source's deltas and root, and the fit's start."""
    targets, g, root = _source()
    n = len(angles)
    targets, g, root = np.repeat(targets[:1], n, 0) @ facing.T, facing @ np.repeat(g[:1], n, 0), \
        np.repeat(root[:1], n, 0) @ facing.T
    i = kp.KEYPOINT_INDEX
    elbow, hand = i["right_elbow"], [i["right_wrist"], i["right_index1"], i["right_ring1"]]
    d0 = targets[0, hand[0]] - targets[0, elbow]
    u = np.cross(d0, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(d0 / np.linalg.norm(d0), u)
    phi = np.radians(20) * np.arange(n)
    turns = axis_angle_to_matrix(np.asarray(angles)[:, None] * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
    swung = targets.copy()
    swung[:, hand] = targets[:, elbow, None] + np.einsum("tab,tkb->tka", turns, targets[:, hand] - targets[:, elbow, None])
    start, _ = source_start(RIG, swung, SourcePose(g, root, np.zeros(g.shape[:2], bool)))
    return swung, g, root, start


def _swung_near_half_a_turn(facing):
    swung, g, root, start = _forearm_swung(np.full(20, np.radians(170)), facing)
    i = kp.KEYPOINT_INDEX
    elbow, wrist = i["right_elbow"], i["right_wrist"]
    j = RIG.joint_names.index("right_elbow")
    direction = np.einsum("tab,b->ta", start[:, j], RIG.rest_positions[RIG.joint_names.index("right_wrist")]
                          - RIG.rest_positions[j])
    wanted = swung[:, wrist] - swung[:, elbow]

    def degrees(a, b):
        cos = np.sum(a * b, 1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))

    assert degrees(direction, wanted).max() < 0.5
    assert rigspace.angle_deg(start[1:, j], start[:-1, j]).max() < degrees(wanted[1:], wanted[:-1]).max() + 1.0 < 6.0


def test_a_bone_that_passes_near_half_a_turn_for_a_frame_keeps_the_sources_twist():
    """The forearm's target 130 degrees from its source direction, 170 for one frame, the axis
    circling 20 degrees a frame: going on from the frame before there and back to the smallest
    swing after it twisted the forearm from its source (a network's fold did it by 137 degrees)."""
    angles = np.where(np.arange(20) == 10, np.radians(170), np.radians(130))
    _, g, _, start = _forearm_swung(angles)
    j = RIG.joint_names.index("right_elbow")
    axis = RIG.rest_positions[RIG.joint_names.index("right_wrist")] - RIG.rest_positions[j]
    twist = rigspace.twist_deg(np.swapaxes(_local(g)[:, j], -1, -2) @ _local(start)[:, j],
                               np.tile(axis / np.linalg.norm(axis), (len(g), 1)))
    assert twist.max() < 1.0, f"the forearm twisted {twist.max():.0f} degrees from its source"
