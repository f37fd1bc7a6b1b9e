"""Keypoints, skeletons, rig maps and pose fitting (bpy-free core)."""

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core import rotations as rot
from refit_addon.core.procedural import walk
from refit_addon.core.posefit import fit_pose, load_initializer, rest_alignment, retarget_to_refit
from refit_addon.core.rigmaps import (SCHEMES, KeypointRig, RigMapError, detect_rig_map,
                                      refit_keypoint_rig, rig_map_from_dict)
from refit_addon.core.skeleton import (Skeleton, forward_kinematics, local_rotations_from_world,
                                       refit_body, refit_rest_keypoints)


def random_pose(n_frames, n_joints, scale=0.35, seed=0):
    """Smooth random local rotations: a sum of slow sinusoids per joint axis."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n_frames)[:, None, None]
    aa = scale * (np.sin(t * rng.uniform(0.5, 2, (1, n_joints, 3)) + rng.uniform(0, 6, (1, n_joints, 3))))
    return rot.axis_angle_to_matrix(aa)


# --- keypoints --------------------------------------------------------------------------------

def test_keypoint_table_matches_the_paper():
    assert kp.NUM_KEYPOINTS == 28
    assert kp.SMPLX_INDEX[22:] == (23, 24, 25, 34, 40, 49)
    assert all(p < j for j, p in enumerate(kp.KEYPOINT_PARENTS) if p >= 0)
    assert kp.KEYPOINT_NAMES[kp.BODY_PARENTS[kp.KEYPOINT_INDEX["left_wrist"]]] == "left_elbow"


def test_mirroring_twice_is_identity_and_swaps_sides():
    joints = np.random.default_rng(1).normal(size=(5, 28, 3))
    once = kp.mirror_keypoints(joints)
    np.testing.assert_allclose(kp.mirror_keypoints(once), joints)
    li, ri = kp.KEYPOINT_INDEX["left_wrist"], kp.KEYPOINT_INDEX["right_wrist"]
    np.testing.assert_allclose(once[:, ri, 0], -joints[:, li, 0])
    np.testing.assert_allclose(once[:, ri, 1:], joints[:, li, 1:])
    pelvis = kp.KEYPOINT_INDEX["pelvis"]
    assert kp.MIRROR_PERMUTATION[pelvis] == pelvis


def test_mirrored_rest_body_is_the_rest_body():
    rest = refit_rest_keypoints()
    np.testing.assert_allclose(kp.mirror_keypoints(rest), rest, atol=1e-12)


def test_body_part_groups_are_disjoint_where_they_should_be():
    parts = kp.BODY_PARTS
    assert not set(parts["upper_body"]) & set(parts["lower_body"])
    assert set(parts["upper_body"]) | set(parts["lower_body"]) == set(range(28))
    assert set(parts["both_arms"]) == set(parts["left_arm"]) | set(parts["right_arm"])
    assert kp.part_mask("right_arm")[kp.KEYPOINT_INDEX["right_ring1"]] == 1
    with pytest.raises(ValueError, match="unknown body part"):
        kp.part_mask("tail")


# --- rotations and FK -------------------------------------------------------------------------

def test_rotation_conversions_round_trip():
    m = random_pose(7, 5, scale=1.2)
    np.testing.assert_allclose(rot.quaternion_to_matrix(rot.matrix_to_quaternion(m)), m, atol=1e-10)
    np.testing.assert_allclose(rot.axis_angle_to_matrix(rot.matrix_to_axis_angle(m)), m, atol=1e-10)
    np.testing.assert_allclose(rot.rotation_6d_to_matrix(rot.matrix_to_rotation_6d(m)), m, atol=1e-10)


def test_sign_continuity_removes_flips_at_the_wrap():
    angles = np.linspace(0, 4 * np.pi, 50)  # two full turns about Z pass the +-180 degree wrap
    aa = np.zeros((50, 3))
    aa[:, 2] = np.angle(np.exp(1j * angles))
    q = rot.matrix_to_quaternion(rot.axis_angle_to_matrix(aa))
    assert (np.sum(q[1:] * q[:-1], -1) < 0).any()  # raw conversion flips
    qc = rot.make_sign_continuous(q)
    assert (np.sum(qc[1:] * qc[:-1], -1) > 0).all()
    np.testing.assert_allclose(rot.quaternion_to_matrix(qc), rot.quaternion_to_matrix(q), atol=1e-12)


def test_fk_then_inverse_recovers_local_rotations():
    skel = refit_body()
    local = random_pose(10, len(skel))
    g, p = forward_kinematics(skel, local, np.zeros((10, 3)))
    np.testing.assert_allclose(local_rotations_from_world(skel, g), local, atol=1e-10)
    # Torch path agrees and is differentiable.
    lt = torch.tensor(local, requires_grad=True)
    gt, pt = forward_kinematics(skel, lt, torch.zeros(10, 3, dtype=torch.float64))
    np.testing.assert_allclose(pt.detach().numpy(), p, atol=1e-12)
    pt.sum().backward()
    assert lt.grad is not None and torch.isfinite(lt.grad).all()


def test_fk_keeps_bone_lengths():
    skel = refit_body()
    _, p = forward_kinematics(skel, random_pose(6, len(skel), scale=1.0), np.zeros((6, 3)))
    lengths = np.linalg.norm(p[:, 1:] - p[:, skel.parents[1:]], axis=-1)
    np.testing.assert_allclose(lengths, np.broadcast_to(np.linalg.norm(skel.offsets[1:], axis=-1), lengths.shape))


def test_refit_body_is_adult_sized():
    rest = refit_rest_keypoints()
    i = kp.KEYPOINT_INDEX
    eye_height = rest[i["left_eye"], 2]
    assert 1.55 < eye_height < 1.65  # top of head ~ 1.70 m
    assert rest[i["left_hip"], 0] > 0 and rest[i["left_foot"], 1] < rest[i["left_ankle"], 1]  # +X left, -Y forward


def test_reduced_skeleton_keeps_world_rest():
    skel = refit_body()
    keep = [j for j, n in enumerate(skel.names) if n not in ("Spine2", "L_Collar")]
    small = skel.reduced(keep)
    r_full, p_full = skel.rest_pose()
    r_small, p_small = small.rest_pose()
    np.testing.assert_allclose(p_small, p_full[keep], atol=1e-12)
    np.testing.assert_allclose(r_small, r_full[keep], atol=1e-12)


# --- rig maps ---------------------------------------------------------------------------------

def _scheme_bones(scheme, prefix=""):
    return [prefix + names[0] for names in SCHEMES[scheme].values()] + ["Extra_Bone"]


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_rig_detection_recognizes_each_scheme(scheme):
    prefix = "mixamorig:" if scheme == "Mixamo" else ""
    rig_map = detect_rig_map(_scheme_bones(scheme, prefix))
    assert rig_map.scheme == scheme
    assert len(rig_map.bones) == len(SCHEMES[scheme])


def test_mixamo_prefix_variants():
    for prefix in ("mixamorig:", "mixamorig1:", "mixamorig_"):
        rig_map = detect_rig_map(_scheme_bones("Mixamo", prefix))
        assert rig_map.scheme == "Mixamo" and rig_map.bones["left_wrist"] == prefix + "LeftHand"


def test_unmapped_rig_lists_missing_bones():
    bones = [b for b in _scheme_bones("Bandai Namco") if b not in ("Hand_L", "LowerLeg_R")]
    with pytest.raises(RigMapError) as err:
        detect_rig_map(bones)
    msg = str(err.value)
    assert "Bandai Namco" in msg and "left_wrist (Hand_L)" in msg and "right_knee (LowerLeg_R)" in msg


def test_user_rig_map_is_validated():
    bones = _scheme_bones("ReFit body")
    with pytest.raises(RigMapError, match="does not have"):
        rig_map_from_dict("custom", {**detect_rig_map(bones).bones, "head": "Skull"}, bones)
    partial = {k: v for k, v in detect_rig_map(bones).bones.items() if k != "neck"}
    with pytest.raises(RigMapError, match="lacks bones for neck"):
        rig_map_from_dict("custom", partial, bones)


def _bandai_like_skeleton():
    """A Bandai-named skeleton (no spine2, no fingers, no eyes) in a non-T rest: arms down."""
    rest = refit_rest_keypoints()
    i = kp.KEYPOINT_INDEX
    names = ["Hips", "Spine", "Chest", "Neck", "Head", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
             "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R", "Shoulder_L", "UpperArm_L", "LowerArm_L",
             "Hand_L", "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R"]
    src = ["pelvis", "spine1", "spine3", "neck", "head", "left_hip", "left_knee", "left_ankle", "left_foot",
           "right_hip", "right_knee", "right_ankle", "right_foot", "left_collar", "left_shoulder",
           "left_elbow", "left_wrist", "right_collar", "right_shoulder", "right_elbow", "right_wrist"]
    parent_name = {"Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
                   "UpperLeg_L": "Hips", "LowerLeg_L": "UpperLeg_L", "Foot_L": "LowerLeg_L", "Toes_L": "Foot_L",
                   "UpperLeg_R": "Hips", "LowerLeg_R": "UpperLeg_R", "Foot_R": "LowerLeg_R", "Toes_R": "Foot_R",
                   "Shoulder_L": "Chest", "UpperArm_L": "Shoulder_L", "LowerArm_L": "UpperArm_L",
                   "Hand_L": "LowerArm_L", "Shoulder_R": "Chest", "UpperArm_R": "Shoulder_R",
                   "LowerArm_R": "UpperArm_R", "Hand_R": "LowerArm_R"}
    pos = np.array([rest[i[s]] for s in src]) * 1.08
    for side, sign in (("L", 1), ("R", -1)):  # arms hang down: an A/I-pose rest, not the T-pose
        sh = pos[names.index(f"UpperArm_{side}")]
        for k, bone in enumerate((f"LowerArm_{side}", f"Hand_{side}")):
            pos[names.index(bone)] = sh + np.array([0.02 * sign, 0, -0.27 * (k + 1)])
    parents = np.array([-1] + [names.index(parent_name[n]) for n in names[1:]])
    offsets = pos.copy()
    offsets[1:] = pos[1:] - pos[parents[1:]]
    return Skeleton(names, parents, offsets)


def test_keypoints_from_world_equal_keypoints_from_deltas():
    skel = _bandai_like_skeleton()
    rig = KeypointRig.from_skeleton(skel)
    assert set(rig.rig_map.missing) == {"spine2", "left_eye", "right_eye", "left_index1", "left_ring1",
                                        "right_index1", "right_ring1"}
    g, p = forward_kinematics(skel, random_pose(8, len(skel)), np.random.default_rng(2).normal(size=(8, 3)))
    from_world = rig.keypoints_from_world(g, p, skel.names)
    deltas = torch.tensor(g[:, [skel.names.index(b) for b in rig.bone_names]] @ np.swapaxes(rig.rest_rotations, -1, -2))
    from_deltas = rig.keypoints_from_deltas(deltas, torch.tensor(p[:, 0])).numpy()
    np.testing.assert_allclose(from_world, from_deltas, atol=1e-10)
    i = kp.KEYPOINT_INDEX
    np.testing.assert_allclose(from_world[:, i["spine2"]], (from_world[:, i["spine1"]] + from_world[:, i["spine3"]]) / 2)


def test_synthesized_extras_are_anatomical_on_a_non_t_rest():
    rig = KeypointRig.from_skeleton(_bandai_like_skeleton())
    rest = dict(zip(kp.KEYPOINT_NAMES, rig.rest_keypoints()))
    # Eyes in front of (-Y) and above the head; fingers beyond the wrist along the hanging forearm.
    assert rest["left_eye"][1] < rest["head"][1] - 0.05 and rest["left_eye"][2] > rest["head"][2]
    assert rest["left_eye"][0] > 0 > rest["right_eye"][0]
    assert rest["left_index1"][2] < rest["left_wrist"][2] - 0.05
    assert rest["left_index1"][1] < rest["left_ring1"][1]  # index finger to the front


def test_rest_alignment_maps_rig_bones_onto_the_refit_body():
    rig = KeypointRig.from_skeleton(_bandai_like_skeleton())
    refit = refit_keypoint_rig()
    align = rest_alignment(rig)
    rk, fk = rig.rest_keypoints(), refit.rest_keypoints()
    i = kp.KEYPOINT_INDEX
    j = rig.joint_names.index("left_shoulder")
    bone_rig = rk[i["left_elbow"]] - rk[i["left_shoulder"]]
    bone_ref = fk[i["left_elbow"]] - fk[i["left_shoulder"]]
    turned = align[j] @ bone_rig
    np.testing.assert_allclose(turned / np.linalg.norm(turned), bone_ref / np.linalg.norm(bone_ref), atol=1e-9)


def test_rest_alignment_turns_every_joints_bone_onto_the_refit_bodys():
    """Every fit joint with children, the first hip included: its bone towards the mean of its
    children lands on the ReFit body's, here on a rig whose left leg stands 20 degrees out."""
    skel = _bandai_like_skeleton()
    offsets = skel.offsets.copy()
    knee = skel.names.index("LowerLeg_L")
    offsets[knee] = rot.axis_angle_to_matrix(np.array([0.0, np.radians(-20), 0.0])) @ offsets[knee]
    rig = KeypointRig.from_skeleton(Skeleton(skel.names, skel.parents, offsets))
    align = rest_alignment(rig)
    rk = dict(zip(kp.KEYPOINT_NAMES, rig.rest_keypoints()))
    fk = dict(zip(kp.KEYPOINT_NAMES, refit_keypoint_rig().rest_keypoints()))
    children = {j: [rig.joint_names[c] for c in np.flatnonzero(rig.parents == j)] for j in range(rig.num_joints)}
    for k in np.flatnonzero(rig.carrier >= 0):
        children[rig.carrier[k]].append(kp.KEYPOINT_NAMES[k])
    checked = []
    for j, name in enumerate(rig.joint_names[1:], 1):
        if children[j]:
            turned = align[j] @ (np.mean([rk[c] for c in children[j]], 0) - rk[name])
            ref = np.mean([fk[c] for c in children[j]], 0) - fk[name]
            np.testing.assert_allclose(turned / np.linalg.norm(turned), ref / np.linalg.norm(ref), atol=1e-9,
                                       err_msg=name)
            checked.append(name)
    assert checked[0] == "left_hip" and len(checked) >= 15


# --- pose fitting -----------------------------------------------------------------------------

def _refit_targets(n_frames=60, seed=0):
    """The procedural walk with a random turn on every joint: realistic, yet never seen in training."""
    skel = refit_body()
    local, root = walk(n_frames)
    g, p = forward_kinematics(skel, local @ random_pose(n_frames, len(skel), scale=0.15, seed=seed), root)
    return refit_keypoint_rig().keypoints_from_world(g, p, skel.names), g


def test_fit_recovers_refit_body_poses():
    targets, g = _refit_targets()
    fit = fit_pose(refit_keypoint_rig(), targets, initializer=load_initializer(), steps=120)
    assert fit.error.mean() < 0.01, f"mean error {fit.error.mean() * 100:.2f} cm"
    # Rotations, not only positions: the wrist triangle (index1, ring1) pins its orientation.
    j = fit.rig.joint_names.index("left_wrist")
    angle = np.arccos(np.clip((np.trace(np.swapaxes(fit.world_rotations[:, j], -1, -2) @ g[:, 20], axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    assert np.degrees(angle).mean() < 12


def test_fit_beats_rest_start():
    targets, _ = _refit_targets(seed=3)
    rig = refit_keypoint_rig()
    with_mlp = fit_pose(rig, targets, initializer=load_initializer(), steps=60, retry_cm=None)
    from_rest = fit_pose(rig, targets, initializer=None, steps=60, retry_cm=None)
    assert with_mlp.error.mean() < from_rest.error.mean()


def test_fit_on_a_bvh_style_rig_through_alignment():
    skel = _bandai_like_skeleton()
    rig = KeypointRig.from_skeleton(skel)
    g, p = forward_kinematics(skel, random_pose(40, len(skel), scale=0.25, seed=5), np.tile([0, 0, 1.0], (40, 1)))
    targets = rig.keypoints_from_world(g, p, skel.names)
    fit = fit_pose(rig, targets, initializer=load_initializer(), steps=120)
    assert fit.error.mean() < 0.015, f"mean error {fit.error.mean() * 100:.2f} cm"
    # The retargeted ReFit pose reproduces the rig's bone directions.
    d_ref = retarget_to_refit(rig, g, skel.names)
    ref_kp = refit_keypoint_rig().keypoints_from_deltas(torch.tensor(d_ref), torch.zeros(40, 3)).numpy()
    i = kp.KEYPOINT_INDEX
    for a, b in (("left_shoulder", "left_elbow"), ("right_knee", "right_ankle")):
        u = targets[:, i[b]] - targets[:, i[a]]
        v = ref_kp[:, i[b]] - ref_kp[:, i[a]]
        cos = np.sum(u * v, -1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)
        assert cos.min() > 0.999


def test_fit_keeps_feet_above_the_floor():
    # An edit whose legs came out too long: the feet keypoints sink 8 cm below the floor.
    from refit_addon.core.feet import ground_height
    from refit_addon.core.posefit import FLOOR_KEYPOINTS
    targets, _ = _refit_targets(n_frames=30, seed=4)
    floor = ground_height(targets)
    sunk = targets.copy()
    feet = [kp.KEYPOINT_INDEX[n] for n in ("left_ankle", "left_foot")]
    sunk[10:20, feet, 2] -= sunk[10:20, feet, 2].min() - floor + 0.08
    rig = refit_keypoint_rig()
    free = fit_pose(rig, sunk, initializer=load_initializer())
    held = fit_pose(rig, sunk, initializer=load_initializer(), floor=floor)
    assert free.keypoints[:, FLOOR_KEYPOINTS, 2].min() < floor - 0.04    # fitted exactly, the foot goes through
    assert held.keypoints[:, FLOOR_KEYPOINTS, 2].min() > floor - 0.01
    # The floor changes nothing where the feet are above it.
    others = np.r_[0:8, 22:30]
    assert np.abs(held.keypoints[others] - free.keypoints[others]).max() < 0.01


def test_the_initializers_start_turns_with_the_character():
    """The MLP sees each frame heading-free; its start is turned back to the frame's heading,
    so the same pose facing another way starts turned by that much."""
    from refit_addon.core.posefit import initial_deltas

    targets, _ = _refit_targets(n_frames=6, seed=2)
    turn = rot.axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(90)]))
    rig, net = refit_keypoint_rig(), load_initializer()
    plain = initial_deltas(rig, torch.tensor(targets), net).numpy()
    turned = initial_deltas(rig, torch.tensor(targets @ turn.T), net).numpy()
    np.testing.assert_allclose(turned, turn @ plain, atol=1e-5)


def test_the_fit_takes_the_steps_it_is_given_and_retries_twice_at_most(monkeypatch):
    from refit_addon.core import posefit

    targets, _ = _refit_targets(n_frames=8, seed=6)
    rig = refit_keypoint_rig()
    unfitted = fit_pose(rig, targets, initializer=None, steps=0, retry_cm=None)
    np.testing.assert_allclose(unfitted.deltas, np.broadcast_to(np.eye(3), unfitted.deltas.shape), atol=1e-6)
    rounds = []
    monkeypatch.setattr(posefit, "_retry_bad_frames", lambda *args: rounds.append(args[6]) or True)
    fit_pose(rig, targets, initializer=None, steps=3, retry_cm=0.001)
    assert rounds == [6, 6]           # two rounds of twice the steps, though every round "improved"


def test_a_two_frame_fit_is_finite():
    """A two-frame selection fits, from the rest pose and from the source alike (the smoothness
    term needs three frames)."""
    from refit_addon.core.posefit import SourcePose

    targets, g = _refit_targets(n_frames=2, seed=7)
    rig = refit_keypoint_rig()
    assert np.isfinite(fit_pose(rig, targets, initializer=None, steps=5).error).all()
    deltas = g[:, [refit_body().names.index(b) for b in rig.bone_names]] @ np.swapaxes(rig.rest_rotations, -1, -2)
    source = SourcePose(deltas, targets[:, 0], np.zeros(deltas.shape[:2], bool))
    assert np.isfinite(fit_pose(rig, targets, source=source, steps=5).error).all()


def test_missing_initializer_weights_say_how_to_make_them(tmp_path):
    with pytest.raises(FileNotFoundError) as err:
        load_initializer(tmp_path / "none.safetensors")
    assert str(err.value) == (f"pose initializer weights not found at {tmp_path / 'none.safetensors'}; "
                              "train them with scripts/train_pose_initializer.py")


def test_fit_rejects_bad_targets():
    rig = refit_keypoint_rig()
    with pytest.raises(ValueError, match="frames, 28, 3"):
        fit_pose(rig, np.zeros((10, 22, 3)))
    bad = np.zeros((4, 28, 3))
    bad[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_pose(rig, bad)


def test_the_fits_adam_is_torchs():
    """posefit's Adam (written out to spare torch.optim's 2 s import) takes torch.optim.Adam's steps."""
    from refit_addon.core.posefit import _Adam

    target = torch.randn(5, 6, generator=torch.Generator().manual_seed(0))
    start = torch.randn(5, 6, generator=torch.Generator().manual_seed(1))
    mine, theirs = start.clone().requires_grad_(True), start.clone().requires_grad_(True)
    ours, reference = _Adam([mine], lr=0.2), torch.optim.Adam([theirs], lr=0.2)
    for _ in range(60):
        (mine - target).pow(4).sum().backward()
        ours.step()
        reference.zero_grad()
        (theirs - target).pow(4).sum().backward()
        reference.step()
    torch.testing.assert_close(mine, theirs, rtol=0, atol=1e-6)
    assert (mine - target).pow(4).sum() < 0.01 * (start - target).pow(4).sum()   # and it minimises


def _retry_inputs(worst: list[float]):
    n = len(worst)
    error = torch.tensor(worst, dtype=torch.float64)[:, None].repeat(1, 3)        # (T, keypoints)
    deltas = torch.arange(n, dtype=torch.float64)[:, None, None, None].expand(n, 2, 3, 3).clone()
    target = torch.arange(n, dtype=torch.float64)[:, None, None].expand(n, 4, 3).clone()
    return target, deltas, torch.zeros(n, 3, dtype=torch.float64), error


def _recording_refine(seen: dict):
    def refine(rig, target, starts, root, steps, lr, smooth, floor):
        seen.update(frames=target[:, 0, 0].tolist(), starts=starts[:, 0, 0, 0].tolist())
        return starts + 100, root, torch.zeros(len(starts), 3, dtype=torch.float64)
    return refine


def test_the_retry_refits_the_frames_past_its_limit_from_themselves_and_the_nearest_good_frame(monkeypatch):
    """The limit is retry_cm (a frame at it is good); each bad frame starts again from where it
    is and from the nearest good frame's pose, and the better fit is written back."""
    from refit_addon.core import posefit

    seen = {}
    monkeypatch.setattr(posefit, "_refine", _recording_refine(seen))
    target, deltas, root, error = _retry_inputs([0.005, 0.005, 0.02, 0.005, 0.05, 0.005, 0.005, 0.005])
    assert posefit._retry_bad_frames(None, target, deltas, root, error, 2.0, 5, 0.1, None)
    assert seen == {"frames": [4.0, 4.0], "starts": [4.0, 3.0]}
    assert error[4].max() == 0 and error[2].max() == 0.02 and deltas[4, 0, 0, 0] == 104


def test_the_retry_limit_rises_to_twice_the_median_worst_error(monkeypatch):
    from refit_addon.core import posefit

    seen = {}
    monkeypatch.setattr(posefit, "_refine", _recording_refine(seen))
    target, deltas, root, error = _retry_inputs([0.015] * 6 + [0.035, 0.029])   # limit max(2 cm, 3 cm)
    assert posefit._retry_bad_frames(None, target, deltas, root, error, 2.0, 5, 0.1, None)
    assert seen["frames"] == [6.0, 6.0]


def test_the_heading_turns_every_frame_to_face_minus_y():
    """The initializer sees each frame as if facing Blender's front: the body's left along +X."""
    from refit_addon.core.posefit import heading_rotation

    i = kp.KEYPOINT_INDEX
    angles = np.radians([0.0, 30.0, 90.0, 135.0, -100.0])
    joints = np.zeros((len(angles), kp.NUM_KEYPOINTS, 3))
    left = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], -1)
    for name, side in (("left_hip", 1), ("right_hip", -1), ("left_shoulder", 1), ("right_shoulder", -1)):
        joints[:, i[name]] = side * 0.2 * left + [0.0, 0.0, 1.0]
    heading = heading_rotation(torch.from_numpy(joints)).numpy()
    np.testing.assert_allclose(heading @ left[..., None], np.tile([[1.0], [0.0], [0.0]], (len(angles), 1, 1)),
                               atol=1e-9)


def test_the_initializer_sees_every_rig_at_the_refit_bodys_size():
    from refit_addon.core.posefit import initializer_input

    targets, _ = _refit_targets(n_frames=4, seed=1)
    plain, _ = initializer_input(torch.tensor(targets), 1.0)
    bigger, _ = initializer_input(torch.tensor(targets * 1.25), 1.25)
    torch.testing.assert_close(bigger, plain)


def test_a_planted_foot_counts_more_in_the_fit(monkeypatch):
    """Targets whose left shin is 6 cm too long: the fit from the source must miss somewhere.
    Where the left ball is planted, PLANTED_WEIGHT keeps the miss off the ankle and ball."""
    from refit_addon.core import posefit
    from refit_addon.core.feet import ground_height

    from refit_addon.core.posefit import SourcePose

    targets, g = _refit_targets(n_frames=60, seed=4)
    floor = ground_height(targets)
    i = kp.KEYPOINT_INDEX
    long_shin = targets.copy()
    long_shin[:, i["left_knee"], 2] += 0.06
    rig = refit_keypoint_rig()
    planted = long_shin[:, i["left_foot"], 2] < floor + 0.04
    assert planted.sum() >= 4
    feet = [i["left_ankle"], i["left_foot"]]
    source = SourcePose(g, targets[:, 0], np.zeros(g.shape[:2], bool))     # the ReFit body: deltas are g
    weighted = fit_pose(rig, long_shin, source=source, floor=floor)
    monkeypatch.setattr(posefit, "PLANTED_WEIGHT", 1.0)
    plain = fit_pose(rig, long_shin, source=source, floor=floor)
    assert weighted.error[planted][:, feet].mean() < 0.7 * plain.error[planted][:, feet].mean()
