"""Training data: triplet generators, instructions, cache and window sampler (bpy-free).

Most tests run on small synthetic motion on the ReFit body (the procedural walk, a wave and a
kick made from it) assembled into an in-memory cache; the real cache is checked when present
(REFIT_CACHE, default ../cache/refit_data beside the repository).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core.canonical import blender_to_model, canonicalize_segment
from refit_addon.core.datasets import BANDAI, ClipInfo
from refit_addon.core.procedural import walk
from refit_addon.core.rotations import axis_angle_to_matrix, matrix_to_quaternion
from refit_addon.core.skeleton import REFIT_BONE_NAMES, forward_kinematics, refit_body
from refit_addon.core.splits import split_of
from refit_addon.training import adjustments, alignment, body, cutmix, instructions
from refit_addon.training.evaluation import evaluation_triplets
from refit_addon.training.motion_cache import MotionCache, assemble
from refit_addon.training.sampler import CONTEXT, TASKS, WindowSampler, canonicalize_pair, fit_normalization

J = kp.KEYPOINT_INDEX
BONE = {n: i for i, n in enumerate(REFIT_BONE_NAMES)}
REAL_CACHE = Path(os.environ.get("REFIT_CACHE", Path(__file__).resolve().parents[2] / "cache" / "refit_data"))


def _rot(axis: str, angle) -> np.ndarray:
    aa = np.zeros(np.shape(angle) + (3,))
    aa[..., "XYZ".index(axis)] = angle
    return axis_angle_to_matrix(aa)


def world_deltas(local: np.ndarray, root: np.ndarray) -> np.ndarray:
    """World deltas of the ReFit body (its rest rotations are identity: world rotations)."""
    rotations, _ = forward_kinematics(refit_body(), local, root)
    return rotations


def walking(n_frames=40, cadence=0.9, arm_swing=18.0):
    local, root = walk(n_frames, fps=10.0, cadence_hz=cadence, arm_swing_deg=arm_swing)
    return world_deltas(local, root), root


def standing(n_frames):
    """Local rotations of the ReFit body standing straight, arms hanging; its pelvis path."""
    local = np.tile(np.eye(3), (n_frames, 22, 1, 1))
    for side, sign in (("L", 1.0), ("R", -1.0)):
        local[:, BONE[f"{side}_Shoulder"]] = _rot("Y", np.full(n_frames, sign * np.radians(75)))
    return local, np.tile(body.REFIT.rest_positions[0], (n_frames, 1))


def waving(n_frames=40):
    """Standing with the right arm raised and waving at the elbow (a MotionCutMix donor)."""
    local, root = standing(n_frames)
    t = np.arange(n_frames) / 10.0
    local[:, BONE["R_Collar"]] = _rot("Y", np.full(n_frames, np.radians(15)))
    local[:, BONE["R_Shoulder"]] = _rot("Y", np.full(n_frames, np.radians(60)))
    local[:, BONE["R_Elbow"]] = _rot("Z", 0.6 * np.sin(2 * np.pi * 1.2 * t))
    return world_deltas(local, root), root


def kicking(n_frames=40, peak_deg=70.0):
    """Standing, the left leg kicking forward once (peak at frame 20)."""
    local, root = standing(n_frames)
    bump = np.exp(-0.5 * ((np.arange(n_frames) - 20) / 3.0) ** 2)
    local[:, BONE["L_Hip"]] = _rot("X", -np.radians(peak_deg) * bump)
    return world_deltas(local, root), root


def _name_in(split: str, stem: str) -> str:
    """A Bandai-style file name whose fixed split is ``split``."""
    return next(f"{stem}_{k:03d}" for k in range(1, 1000) if split_of(BANDAI, f"{stem}_{k:03d}") == split)


def _info(name: str) -> ClipInfo:
    _, content, style, take = name.split("_")
    return ClipInfo(BANDAI, name, name + ".bvh", content, style, int(take), None, None, f"{content} {style}",
                    "CC BY-NC 4.0", 10.0, 0)


@pytest.fixture(scope="module")
def synthetic_cache() -> MotionCache:
    clips = []
    for split in ("train", "val", "test"):     # every split, so a leak between them can show
        clips += [
            (_info(_name_in(split, "dataset-2_walk_normal")), *walking(48, 0.9, 18.0)),
            (_info(_name_in(split, "dataset-2_walk_elderly")), *walking(64, 0.65, 8.0)),
            (_info(_name_in(split, "dataset-2_wave-right-hand_normal")), *waving(40)),
            (_info(_name_in(split, "dataset-1_kick_normal")), *kicking(40)),
        ]
    cache = assemble(clips, log=lambda line: None)
    cache.stats = fit_normalization(cache, n_windows=1000)
    return cache


def bone_lengths(joints) -> np.ndarray:
    """(..., 27) distance of every keypoint to its parent keypoint."""
    joints = np.asarray(joints)
    parents = np.array(kp.KEYPOINT_PARENTS)
    return np.linalg.norm(joints[..., 1:, :] - joints[..., parents[1:], :], axis=-1)


REST_BONES = bone_lengths(body.REFIT.rest_keypoints())


def fk(deltas, root) -> np.ndarray:
    as64 = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    return body.keypoints(as64(deltas), as64(root)).numpy()


# --- body ---------------------------------------------------------------------------------------


def test_bone_scales_resize_exactly_the_bones_below_each_joint():
    deltas, root = walking(12)
    rng = np.random.default_rng(3)
    scale = body.random_bone_scales(rng, 1)[0]
    assert np.allclose(scale, scale[kp.MIRROR_PERMUTATION[:22]]) and scale.min() >= 0.9 and scale.max() <= 1.1
    joints = body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root), torch.from_numpy(scale)).numpy()
    parent_joint = np.array([kp.KEYPOINT_PARENTS[k] for k in range(1, kp.NUM_KEYPOINTS)])
    assert np.allclose(bone_lengths(joints), REST_BONES * scale[parent_joint], atol=1e-6)
    assert not np.allclose(bone_lengths(joints), REST_BONES, atol=1e-3)


def test_frame_table_reads_between_frames_and_keeps_bones():
    deltas, root = walking(20, cadence=0.5)   # slow enough that halfway poses are near the chord
    table = body.FrameTable(matrix_to_quaternion(deltas), root)
    d, r = table(np.array([[3.0, 3.5, 4.0]]))
    joints = fk(d.double(), r.double())[0]
    assert np.allclose(bone_lengths(joints), REST_BONES, atol=1e-4)
    ref = fk(deltas, root)
    assert np.abs(joints[0] - ref[3]).max() < 1e-5 and np.abs(joints[2] - ref[4]).max() < 1e-5
    halfway = 0.5 * (ref[3] + ref[4])
    assert np.abs(joints[1] - halfway).max() < 0.01 < np.abs(ref[3] - ref[4]).max()


# --- MotionCutMix -------------------------------------------------------------------------------


def _base_and_donor():
    base = tuple(torch.from_numpy(x)[None] for x in walking(20))
    donor = tuple(torch.from_numpy(x)[None] for x in waving(20))
    return base, donor


@pytest.mark.parametrize("part", cutmix.PARTS)
def test_cutmix_hard_mask_replaces_exactly_the_part(part):
    base, donor = _base_and_donor()
    weights = torch.from_numpy(cutmix.part_weights(part, 0.0))[None]
    mixed = cutmix.cut_mix(base, donor, weights)
    joints, base_joints = fk(*mixed)[0], fk(*base)[0]
    assert np.allclose(bone_lengths(joints), REST_BONES, atol=1e-5)
    outside = kp.part_mask(part) == 0
    if part == "lower_body":  # the donor's legs and root path; the base's torso, lean and arms
        leg = [J[f"{s}_{n}"] for s in ("left", "right") for n in ("hip", "knee", "ankle", "foot")]
        legs = lambda d, j: np.einsum("tji,tkj->tki", d[0, :, 0].numpy(), j[:, leg] - j[:, :1])  # noqa: E731
        assert np.allclose(legs(mixed[0], joints), legs(donor[0], fk(*donor)[0]), atol=1e-5)
        chest = lambda d, j: np.einsum("tji,tkj->tki", d[0, :, 9].numpy(), j[:, 12:] - j[:, 9:10])  # noqa: E731
        assert np.allclose(chest(mixed[0], joints), chest(base[0], base_joints), atol=1e-5)
        lean = lambda j: adjustments.series("lean", torch.from_numpy(j)).numpy()  # noqa: E731
        assert np.abs(lean(joints) - lean(base_joints)).max() < 2.0
    else:
        assert np.allclose(joints[:, outside], base_joints[:, outside], atol=1e-5)
    # Inside, the donor's pose relative to where the part hangs from: the arm from the chest.
    if part in ("right_arm", "both_arms", "upper_body"):
        donor_joints = fk(*donor)[0]
        chest, collar, wrist = J["spine3"], J["right_collar"], J["right_wrist"]
        local = lambda d, j: np.einsum("tji,tj->ti", d[0, :, chest].numpy(), j[:, wrist] - j[:, collar])  # noqa: E731
        assert np.allclose(local(mixed[0], joints), local(donor[0], donor_joints), atol=1e-5)
        assert not np.allclose(joints[:, wrist], base_joints[:, wrist], atol=0.05)


def test_cutmix_upper_body_keeps_the_donors_lean_in_the_world():
    """A bow is mostly hip flexion: the transplanted torso keeps its world lean on the base's legs."""
    base, donor = _base_and_donor()
    bow = torch.from_numpy(_rot("X", np.full(20, np.radians(35))))       # the whole donor pitched forward
    donor = (bow[None, :, None] @ donor[0], donor[1])
    mixed = cutmix.cut_mix(base, donor, torch.from_numpy(cutmix.part_weights("upper_body", 0.0))[None])
    lean = lambda motion: adjustments.series("lean", torch.from_numpy(fk(*motion)[0])).numpy()  # noqa: E731
    assert lean(donor).mean() > 30 and np.abs(lean(mixed) - lean(donor)).max() < 2.0
    lower = kp.part_mask("lower_body") == 1
    assert np.allclose(fk(*mixed)[0][:, lower], fk(*base)[0][:, lower], atol=1e-5)


def test_cutmix_soft_mask_feathers_the_boundary_joint():
    base, donor = _base_and_donor()
    weights = cutmix.part_weights("right_arm", 0.4)
    assert weights[J["right_collar"]] == pytest.approx(0.6)
    assert weights[J["right_shoulder"]] == 1.0 and weights[J["spine3"]] == 0.0
    lower = cutmix.part_weights("lower_body", 0.4)
    assert lower[J["spine1"]] == pytest.approx(0.4) and lower[J["pelvis"]] == 1.0 and lower[J["neck"]] == 0.0
    mixed = cutmix.cut_mix(base, donor, torch.from_numpy(weights)[None])
    hard = cutmix.cut_mix(base, donor, torch.from_numpy(cutmix.part_weights("right_arm", 0.0))[None])
    collar = J["right_collar"]
    local = lambda d: d[0, :, 9].transpose(-1, -2) @ d[0, :, collar]  # collar relative to spine3  # noqa: E731

    def angle(a, b):
        return np.degrees(np.arccos(np.clip((np.trace(np.swapaxes(a, -1, -2) @ b, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))

    full = angle(local(base[0]).numpy(), local(hard[0]).numpy())
    part = angle(local(base[0]).numpy(), local(mixed[0]).numpy())
    moving = full > 1.0
    assert moving.any() and np.allclose(part[moving], 0.6 * full[moving], rtol=0.02, atol=0.05)
    outside = kp.part_mask("right_arm") == 0
    assert np.allclose(fk(*mixed)[0][:, outside], fk(*base)[0][:, outside], atol=1e-5)


# --- fine-grained adjustments --------------------------------------------------------------------


def _adjusted(kind, amount, side, motion, profile=None):
    deltas, root = (torch.from_numpy(x)[None] for x in motion)
    profile = torch.ones(1, deltas.shape[1]) if profile is None else torch.from_numpy(profile)[None]
    joints = body.keypoints(deltas, root)
    edited = adjustments.adjust(kind, deltas, root, joints, np.array([amount]), np.array([side], dtype=object),
                                profile.double())
    return joints[0].numpy(), fk(*edited)[0]


CASES = [("arm_raise", 30.0, "left", walking), ("arm_raise", -30.0, "right", waving),
         ("arm_raise", 45.0, "both", walking), ("lean", 20.0, "", walking), ("lean", -10.0, "", walking),
         ("head_turn", -40.0, "", walking), ("head_pitch", 15.0, "", walking), ("crouch", -0.1, "", walking),
         ("stance", 0.2, "", walking), ("stance", -0.05, "", walking), ("arm_swing", 2.0, "both", walking),
         ("arm_swing", 0.5, "right", walking), ("kick_height", 15.0, "left", kicking)]


@pytest.mark.parametrize("kind,amount,side,make", CASES)
def test_adjustment_changes_its_quantity_by_the_amount(kind, amount, side, make):
    source, target = _adjusted(kind, amount, side, make(40))
    tolerance = {"deg": 0.05, "m": 1e-4, "x": 1e-3}[adjustments.KINDS[kind].unit]
    assert adjustments.change(kind, source, target, side) == pytest.approx(amount, abs=tolerance)
    assert np.allclose(bone_lengths(target), REST_BONES, atol=1e-5)
    untouched = adjustments.edit_mask(kind, side) == 0
    assert np.allclose(target[:, untouched], source[:, untouched], atol=1e-6)
    assert np.abs(target - source).max() > 0.01


def test_crouch_and_stance_keep_the_feet_planted():
    motion = walking(40)
    source, target = _adjusted("crouch", -0.2, "", motion)
    feet = [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]]
    assert np.abs(target[:, feet] - source[:, feet]).max() < 1e-4
    assert (target[:, 0, 2] - source[:, 0, 2]) == pytest.approx(np.full(40, -0.2), abs=1e-6)
    source, target = _adjusted("stance", 0.1, "", motion)
    left, _ = adjustments.body_axes(torch.from_numpy(source))
    shift = np.einsum("tkc,tc->tk", target[:, [J["left_ankle"], J["right_ankle"]]]
                      - source[:, [J["left_ankle"], J["right_ankle"]]], left.numpy())
    assert np.allclose(shift, [0.05, -0.05], atol=1e-4)
    assert np.abs(target[:, feet, 2] - source[:, feet, 2]).max() < 1e-4   # not lifted off the ground


def test_adjustment_over_a_sub_range_ramps_in_and_out():
    motion = walking(40)
    profile = adjustments.ramp_profile(40, 10, 30, 4)
    assert profile[:10].max() == 0 and profile[30:].max() == 0 and profile[14:26].min() == 1
    source, target = _adjusted("lean", 20.0, "", motion, profile)
    assert adjustments.change("lean", source, target, frames=(14, 26)) == pytest.approx(20.0, abs=0.05)
    assert np.allclose(target[:10], source[:10], atol=1e-6) and np.allclose(target[30:], source[30:], atol=1e-6)
    steps = np.abs(np.diff(adjustments.series("lean", torch.from_numpy(target)).numpy()))
    assert steps.max() < 8.0   # ramped, not switched


def test_speed_warp_plays_the_motion_faster():
    times = adjustments.warp_times(np.array([2.0, 0.5]), np.ones((2, 16)))
    assert np.allclose(times[0], 2 * np.arange(16)) and np.allclose(times[1], 0.5 * np.arange(16))
    # Turning on the spot while gliding forward: every keypoint at a constant speed.
    t = np.arange(60) / 10.0
    deltas = _rot("Z", 0.5 * t)[:, None].repeat(22, axis=1)
    root = body.REFIT.rest_positions[0] + np.stack([0.3 * t, 0 * t, 0 * t], -1)
    table = body.FrameTable(matrix_to_quaternion(deltas), root)
    source = fk(*(x.double() for x in table(np.arange(16.0)[None])))[0]
    faster = fk(*(x.double() for x in table(times[:1])))[0]
    slower = fk(*(x.double() for x in table(times[1:])))[0]
    assert adjustments.change("speed", source, faster) == pytest.approx(2.0, rel=0.05)
    assert adjustments.change("speed", source, slower) == pytest.approx(0.5, rel=0.05)


def test_feasibility_excludes_amounts_that_would_clamp():
    joints = body.keypoints(*(torch.from_numpy(x)[None] for x in walking(30)))
    ok = adjustments.feasible("arm_raise", joints, np.array(["left"], dtype=object))[0]
    elevation = adjustments.series("arm_raise", joints[0], "left").numpy()
    for amount, fits in zip(adjustments.KINDS["arm_raise"].amounts, ok.numpy()):
        assert fits == (elevation.max() + amount <= 170 and elevation.min() + amount >= 5)
    crouch = adjustments.feasible("crouch", joints, np.array([""], dtype=object))[0].numpy()
    amounts = np.array(adjustments.KINDS["crouch"].amounts)
    assert crouch[amounts < 0].all() and not crouch[amounts > 0].all()   # walking legs straighten fully
    for peak, expected in ((70.0, [True, True]), (145.0, [True, False]), (165.0, [False, False])):
        kick = body.keypoints(*(torch.from_numpy(x)[None] for x in kicking(40, peak)))
        assert adjustments.feasible("kick_height", kick, np.array(["left"], dtype=object))[0].tolist() == expected
        assert adjustments.feasible("kick_height", kick, np.array(["right"], dtype=object))[0].all()


def test_kick_peaks_and_donor_segments_find_the_action():
    deltas, root = kicking(40)
    peaks = adjustments.kick_peaks(fk(deltas, root))
    assert [side for _, side in peaks] == ["left"] and abs(peaks[0][0] - 20) <= 1
    assert adjustments.kick_peaks(fk(deltas, root + [0.0, 0.0, 1.0])) == []   # hanging, not kicking
    segments = cutmix.donor_segments("wave-right-hand", fk(*waving(40)))
    assert segments == [(0, 40, "wave", "right")]
    assert cutmix.donor_segments("walk", fk(*walking(40)))[0][2] == "walk"
    assert cutmix.donor_segments("kick", fk(*kicking(40)))[0][2:] == ("kick", "left")


# --- instructions and mirroring ------------------------------------------------------------------


def test_mirror_text_swaps_side_words_only():
    assert instructions.mirror_text("raise the left arm and turn right") == "raise the right arm and turn left"
    assert instructions.mirror_text("walk like a bright person") == "walk like a bright person"
    bank = instructions.InstructionBank(instructions.closed_under_mirroring(["wave the left hand", "bow"]))
    assert bank.strings[bank.mirror[bank.index["wave the left hand"]]] == "wave the right hand"
    with pytest.raises(ValueError):
        instructions.InstructionBank(["wave the left hand"])


def test_instructions_have_many_paraphrases_and_name_the_amount():
    old = instructions.style_instructions("normal", "elderly", "walk")
    assert len(old) >= 20 and "walk like an old person" in old
    assert instructions.style_instructions("normal", "old", "walk") == old          # one style, two labels
    back = instructions.style_instructions("sad", "normal", "walk")
    assert "walk normally" in back and any("sad" in s for s in back)
    spec = adjustments.KINDS["arm_raise"]
    texts = instructions.adjustment_instructions("arm_raise", 30.0, "right", spec.amounts, spec.unit)
    assert "raise the right arm by 30 degrees" in texts and all("left" not in t for t in texts)
    small = instructions.adjustment_instructions("lean", 10.0, "", adjustments.KINDS["lean"].amounts, "deg")
    assert "lean forward a bit" in small and "lean forward by 10 degrees" in small


def _every_template_instruction() -> set[str]:
    """Every string the templates give any case a cache could hold, mirror images included."""
    styles = ["normal", *instructions.STYLE_WORDS]
    cases = [("style", s, t, c) for s in styles for t in styles if s != t for c in instructions.CONTENT_VERBS]
    cases += [("part", a, side) for a in instructions._PART_TEMPLATES for side in ("left", "right", "both", "")]
    cases += instructions.fine_cases() + [("keep",)]
    strings = {s for case in cases for s in instructions.instructions_for(case)}
    return strings | {instructions.mirror_text(s) for s in strings}


def test_instructions_speak_an_animators_words_in_many_forms():
    """Everyday and animation vocabulary, descriptive forms, analogies, amounts in words
    (issue: a far wider instruction space), and no held-out phrasing among them."""
    from refit_addon.training import heldout_phrasings as hp

    old = instructions.style_instructions("normal", "elderly", "walk")
    assert {"walk like a grandpa", "the character should walk like an old person", "make it look frail"} <= set(old)
    tired = instructions.style_instructions("normal", "exhausted", "walk")
    assert "walk dragging the feet" in tired and not set(tired) & set(old)
    spec = adjustments.KINDS["arm_raise"]
    raised = instructions.adjustment_instructions("arm_raise", 30.0, "right", spec.amounts, spec.unit)
    assert {"raise the right arm by thirty degrees", "the right arm should be higher"} <= set(raised)
    swing = instructions.instructions_for(("fine", "arm_swing", instructions.default_amount("arm_swing", 1), "both"))
    assert {"pump the arms a bit more", "more arm swing"} <= set(swing)
    everything = _every_template_instruction()
    assert len(everything) > 50_000 and all(s == s.lower() for s in everything)
    held = {t.lower() for texts in hp.heldout().values() for t in texts}
    assert not held & everything, sorted(held & everything)


def test_every_case_says_what_it_asks_for_in_words():
    """``asked_edit`` names each adjustment's two directions apart, each donor action and each
    style; a mirrored head turn asks for the other side, as mirror_text swaps it."""
    from refit_addon.core.text import mirror_text
    from refit_addon.training.instructions import _PART_TEMPLATES, STYLE_WORDS, asked_edit, fine_cases

    words = {(kind, amount > (1.0 if adjustments.KINDS[kind].relative else 0.0)): asked_edit(("fine", kind, amount, side))
             for _, kind, amount, side in fine_cases()}
    assert len(set(words.values())) == len(words) == 2 * len(adjustments.KINDS) - 1    # a kick only goes higher
    assert len({asked_edit(("part", action, "right")) for action in _PART_TEMPLATES}) == len(_PART_TEMPLATES)
    assert len({asked_edit(("style", "normal", style, "walk")) for style in STYLE_WORDS}) == len(STYLE_WORDS)
    assert asked_edit(("style", "normal", "elderly", "walk")) == asked_edit(("style", "sad", "old", "run"))
    assert mirror_text(asked_edit(("fine", "head_turn", 40.0, ""))) == asked_edit(("fine", "head_turn", -40.0, ""))
    with pytest.raises(ValueError, match="unknown instruction case"):
        asked_edit(("dance",))


def test_an_adjustment_instruction_asks_for_one_amount():
    # "make the arm swing smaller" once served 0.5 and 0.25: no edit could meet both
    amounts: dict[tuple[str, str], set[float]] = {}
    for _, kind, amount, side in instructions.fine_cases():
        for text in instructions.instructions_for(("fine", kind, amount, side)):
            amounts.setdefault((kind, text), set()).add(amount)
    assert all(len(a) == 1 for a in amounts.values()), [k for k, a in amounts.items() if len(a) > 1]
    assert amounts[("arm_swing", "make the arm swing smaller")] == {0.5}       # the smaller of two
    assert amounts[("arm_swing", "swing the arms a lot less")] == {0.25}
    assert amounts[("stance", "use a wider stance")] == {0.1}
    # What a wording that names no amount asks for, by kind and direction (evaluate_phrasings.py's bar).
    assert {instructions.default_amount(*k) for k in (("stance", 1), ("arm_swing", -1), ("arm_raise", 1))} == \
        {0.1, 0.5, 30.0} and instructions.default_amount("speed", -1) == 0.5
    for kind, direction, text in (("stance", 1, "use a wider stance"), ("arm_swing", -1, "make the arm swing smaller"),
                                  ("speed", 1, "do it faster"), ("speed", -1, "slow it down")):
        assert amounts[(kind, text)] == {instructions.default_amount(kind, direction)}, text
    spec = adjustments.KINDS["arm_swing"]
    left = instructions.adjustment_instructions("arm_swing", 0.5, "left", spec.amounts, spec.unit)
    assert left and all("left" in t for t in left)                              # names its arm

def test_mirrored_batches_mirror_keypoints_words_and_masks(synthetic_cache):
    plain = WindowSampler(synthetic_cache, normalize=False, seed=5, mirror_share=0.0).sample(48)
    flipped = WindowSampler(synthetic_cache, normalize=False, seed=5, mirror_share=1.0).sample(48)
    for key in ("source", "target"):
        a = plain[key].numpy().reshape(48, 16, 28, 3)
        b = flipped[key].numpy().reshape(48, 16, 28, 3)
        assert np.allclose(b, kp.mirror_keypoints(a), atol=1e-4)
    assert flipped["text"] == [instructions.mirror_text(t) for t in plain["text"]]
    assert torch.equal(flipped["mask"], plain["mask"][:, kp.MIRROR_PERMUTATION])
    sided = [t for t in plain["text"] if "left" in t or "right" in t]
    assert sided, "some instructions should name a side"


# --- cache, splits, sampler ------------------------------------------------------------------------


def test_pairs_segments_and_kicks_stay_within_a_split(synthetic_cache):
    clips = synthetic_cache.clips
    assert len(synthetic_cache.pairs) >= 4
    for s, t, _ in synthetic_cache.pairs:
        assert clips[s].split == clips[t].split and clips[s].style != clips[t].style
        assert clips[s].content == clips[t].content and clips[s].subset == clips[t].subset
        path = synthetic_cache.path(np.flatnonzero(synthetic_cache.pairs[:, 0] == s)[0])
        assert path[0] < 1 and path[-1] > clips[t].n_frames - 3 and np.all(np.diff(path) >= 0)
    assert {clips[c].split for c, *_ in synthetic_cache.segments} == {"train", "val", "test"}
    for split in ("train", "val", "test"):
        sampler = WindowSampler(synthetic_cache, split, normalize=False)
        allowed = {i for i, c in enumerate(clips) if c.split == split}
        assert set(sampler.clip_ids) <= allowed
        assert {synthetic_cache.pairs[p, 0] for p in sampler.pair_ids} <= allowed
        assert {s[0] for s in sampler.segments} <= allowed and {k[0] for k in sampler.kicks} <= allowed


def test_kind_weights_share_the_fine_samples(synthetic_cache):
    uniform = WindowSampler(synthetic_cache, normalize=False, seed=2)
    speedy = WindowSampler(synthetic_cache, normalize=False, seed=2, kind_weights={"speed": 50.0})
    assert uniform.kind_probs is None and "speed" in speedy.fine_kinds
    kinds = [k for _ in range(4) for k in speedy._draw("fine", 64)[0].kind]
    plain = [k for _ in range(4) for k in uniform._draw("fine", 64)[0].kind]
    share = kinds.count("speed") / len(kinds)
    expected = 50 / (50 + len(speedy.fine_kinds) - 1)
    assert abs(share - expected) < 0.08 and plain.count("speed") / len(plain) < 0.3
    with pytest.raises(ValueError, match="kind_weights"):
        WindowSampler(synthetic_cache, normalize=False, kind_weights={"sped": 2.0})


def test_style_weights_share_the_style_pairs(synthetic_cache):
    plain = WindowSampler(synthetic_cache, normalize=False, seed=2)
    targets = np.array([plain._pair_key(p)[0] for p in plain.pair_ids])
    style = targets[0]
    weighted = WindowSampler(synthetic_cache, normalize=False, seed=2, style_weights={style: 50.0})
    share = {name: sampler.pair_weights[targets == style].sum() for name, sampler in (("plain", plain),
                                                                                       ("weighted", weighted))}
    assert 0 < share["plain"] < 0.9   # other styles' pairs are there to take share from
    assert share["weighted"] == pytest.approx(50 * share["plain"] / (50 * share["plain"] + 1 - share["plain"]))
    pairs = []   # what the style draw hands on to style_group
    weighted.style_group = lambda pair, start, length: pairs.extend(pair)
    for _ in range(4):
        weighted._draw("style", 64)
    drawn = [weighted._pair_key(p)[0] for p in pairs]
    assert abs(drawn.count(style) / len(drawn) - share["weighted"]) < 0.08
    with pytest.raises(ValueError, match="style_weights"):
        WindowSampler(synthetic_cache, normalize=False, style_weights={"sprightly": 2.0})


def test_cache_saves_and_loads_unchanged(synthetic_cache, tmp_path):
    synthetic_cache.save(tmp_path)
    loaded = MotionCache.load(tmp_path)
    assert loaded.clips == synthetic_cache.clips and loaded.instructions == synthetic_cache.instructions
    assert loaded.segments == synthetic_cache.segments and loaded.kicks == synthetic_cache.kicks
    for name in ("quats", "roots", "pairs", "paths"):
        assert np.array_equal(getattr(loaded, name), getattr(synthetic_cache, name)), name
    assert np.array_equal(loaded.stats.lo, synthetic_cache.stats.lo)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.json", "motion.npz"]


def test_prepare_data_lists_a_caches_instructions_anew_and_keeps_its_motion(synthetic_cache, tmp_path, capsys):
    """--instructions-only: a template change reaches a cache without reading the mocap again."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("prepare_data", Path(__file__).parents[1] / "scripts" / "prepare_data.py")
    prepare_data = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(prepare_data)
    synthetic_cache.save(tmp_path)
    stale = MotionCache.load(tmp_path)
    stale.instructions = stale.instructions[: len(stale.instructions) // 2]     # as an older template set left it
    stale.save(tmp_path)
    assert prepare_data.main(["--out", str(tmp_path), "--instructions-only"]) == 0
    fresh = MotionCache.load(tmp_path)
    assert fresh.instructions == synthetic_cache.instructions and len(fresh.instructions) > len(stale.instructions)
    assert fresh.clips == synthetic_cache.clips and np.array_equal(fresh.quats, synthetic_cache.quats)
    assert np.array_equal(fresh.stats.lo, synthetic_cache.stats.lo)
    assert f"{len(fresh.instructions)} instructions (were {len(stale.instructions)})" in capsys.readouterr().out


def test_measure_instructions_labels_each_instruction_with_the_edit_it_asks_for(synthetic_cache, tmp_path):
    """scripts/measure_instructions.py's labels: a mirror image asks for the same edit, a
    direction is part of an adjustment's edit, and every cache instruction has one."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("measure_instructions",
                                                  Path(__file__).parents[1] / "scripts" / "measure_instructions.py")
    measure = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(measure)
    synthetic_cache.save(tmp_path)
    labels = measure.edit_labels(tmp_path)
    assert set(labels) == set(synthetic_cache.instructions)
    assert labels["walk like a grandpa"] == {"style old"} and labels["keep it as is"] == {"keep"}
    assert labels["raise the right arm by thirty degrees"] == labels["raise the left arm a bit"] == {"fine arm_raise +"}
    assert labels["do it twice as fast"] == {"fine speed +"} and labels["half as fast"] == {"fine speed -"}
    assert labels["wave with the left hand"] == labels["wave with the right hand"] == {"part wave"}


def test_alignment_recovers_a_time_warp():
    deltas, root = walking(80)
    joints = fk(deltas, root)
    warp = 39 * (np.linspace(0, 1, 60) ** 1.3)                         # target frame of each source frame
    lo = np.floor(warp).astype(int)
    w = (warp - lo)[:, None, None]
    source = (1 - w) * joints[lo] + w * joints[np.minimum(lo + 1, 79)]
    path = alignment.align_pairs([alignment.alignment_features(source, 10.0)],
                                 [alignment.alignment_features(joints[:40], 10.0)])[0]
    assert np.abs(path - warp).mean() < 1.0 and np.all(np.diff(path) >= 0)


def test_batched_canonicalization_equals_the_core(synthetic_cache):
    batch = WindowSampler(synthetic_cache, normalize=False, seed=1).finish(
        WindowSampler(synthetic_cache, normalize=False, seed=1)._draw("keep", 4), proportions=False, mirror=False,
        shuffle=False)
    assert np.abs(batch["source"].numpy().reshape(4, 16, 28, 3)[:, 0, 0, [0, 2]]).max() < 1e-5
    rng = np.random.default_rng(0)
    source = blender_to_model(rng.normal(size=(3, 16, 28, 3)))
    target = source + 0.1
    got_source, got_target = canonicalize_pair(source, target)
    for i in range(3):
        expected, transform = canonicalize_segment(source[i])
        assert np.allclose(got_source[i], expected, atol=1e-9)
        assert np.allclose(got_target[i], transform.apply(target[i]), atol=1e-9)


def test_sampler_is_deterministic_and_shapes_are_right(synthetic_cache):
    a = WindowSampler(synthetic_cache, seed=7, mcm_ratio=0.3).sample(64)
    b = WindowSampler(synthetic_cache, seed=7, mcm_ratio=0.3).sample(64)
    c = WindowSampler(synthetic_cache, seed=8, mcm_ratio=0.3).sample(64)
    for key in a:
        same = a[key] == b[key] if key == "text" else torch.equal(a[key], b[key])
        assert same, key
    assert not torch.equal(a["source"], c["source"])
    assert a["source"].shape == a["target"].shape == (64, 16, 84) and a["source"].dtype == torch.float32
    assert a["progress"].min() >= 0 and a["progress"].max() < 0.9
    assert a["text_index"].max() < len(synthetic_cache.instructions)
    assert [synthetic_cache.instructions[i] for i in a["text_index"]] == a["text"]
    assert a["mask"].shape == (64, 28) and ((a["mask"] >= 0) & (a["mask"] <= 1)).all()
    assert set(a["task"].tolist()) == set(range(len(TASKS)))
    assert torch.equal(a["composed"] == 1, a["task"] == TASKS.index("body_part"))
    keep = a["task"] == TASKS.index("keep")
    assert torch.allclose(a["source"][keep], a["target"][keep])
    assert a["source"].abs().max() < 3.0     # normalized: about [-1, 1]


def test_context_frames_of_ramped_edits_are_unedited(synthetic_cache):
    group, = WindowSampler(synthetic_cache, normalize=False, seed=2, ramp_share=1.0)._draw("fine", 40)
    ramped = group.kind != "kick_height"          # a kick's peak gets the full amount
    source, target = fk(*group.source)[ramped], fk(*group.target)[ramped]
    assert len(source) > 20
    assert np.allclose(source[:, :2], target[:, :2], atol=1e-5)
    assert (np.abs(source[:, -1] - target[:, -1]).max(axis=(1, 2)) > 1e-3).mean() > 0.9


def test_sampler_rejects_unknown_task_weights(synthetic_cache):
    with pytest.raises(ValueError):
        WindowSampler(synthetic_cache, task_weights={"body_part": 1.0})
    only_keep = WindowSampler(synthetic_cache, mcm_ratio=0.0, task_weights={"keep": 1.0}).sample(16)
    assert (only_keep["task"] == TASKS.index("keep")).all()


def test_evaluation_triplets_are_fixed_and_measurable(synthetic_cache):
    first = evaluation_triplets(synthetic_cache, "test", n=2, seed=0)
    again = evaluation_triplets(synthetic_cache, "test", n=2, seed=0)
    assert [t.text for t in first] == [t.text for t in again]
    assert {t.task for t in first} == {"style", "body_part", "fine", "keep"}
    for t in first:
        assert t.source.shape == t.target.shape and t.source.shape[1:] == (28, 3)
        assert np.allclose(bone_lengths(t.target), REST_BONES, atol=1e-4)
        if t.adjustment:
            assert t.adjustment.achieved(t.source, t.target) == pytest.approx(t.adjustment.measured)
            if t.adjustment.kind != "speed":
                assert t.adjustment.measured == pytest.approx(t.adjustment.asked, rel=0.05, abs=0.5)
            if t.adjustment.kind == "kick_height":   # the lifted peak is among the frames an edit changes
                angle = adjustments.series("kick_height", torch.from_numpy(t.source).double(), t.adjustment.side)
                assert int(angle.argmax()) >= CONTEXT
    assert any(t.adjustment and t.adjustment.kind == "kick_height" for t in first)


# --- the real cache (only where it has been built) ------------------------------------------------


@pytest.fixture(scope="module")
def real_cache() -> MotionCache:
    if not (REAL_CACHE / "index.json").exists():
        pytest.skip(f"no training cache at {REAL_CACHE} (scripts/prepare_data.py builds it)")
    return MotionCache.load(REAL_CACHE)


def test_real_cache_is_compact_and_complete(real_cache):
    size = sum(f.stat().st_size for f in REAL_CACHE.iterdir() if f.name in ("motion.npz", "index.json"))
    assert size <= 60 * 2 ** 20
    assert real_cache.stats is not None and len(real_cache.clips) > 3000
    assert {c.split for c in real_cache.clips} == {"train", "val", "test"}
    for c in real_cache.clips:
        assert c.split == split_of(c.dataset, c.name)
    names = [c.name for c in real_cache.clips]
    assert len(names) == len(set(names))      # one take, one record, one split
    for s, t, _ in real_cache.pairs:
        assert real_cache.clips[s].split == real_cache.clips[t].split


def test_real_cache_motion_stands_on_the_ground(real_cache):
    rng = np.random.default_rng(0)
    walks = [i for i, c in enumerate(real_cache.clips) if c.content == "walk"]
    for i in rng.choice(walks, 5, replace=False):
        joints = fk(*real_cache.clip_motion(i))
        lowest = joints[:, [J["left_ankle"], J["right_ankle"], J["left_foot"], J["right_foot"]], 2].min(1)
        assert abs(np.median(lowest) - 0.025) < 0.03
        assert np.allclose(bone_lengths(joints), REST_BONES, atol=2e-3)


def test_real_cache_sampler_produces_normalized_windows(real_cache):
    batch = WindowSampler(real_cache, seed=0).sample(128)
    x = torch.cat([batch["source"], batch["target"]]).reshape(-1, 3)
    inside = ((x >= -1) & (x <= 1)).float().mean(0)
    assert (inside > 0.85).all()


def test_onset_windows_start_from_the_source(synthetic_cache):
    """Style and body-part windows drawn as onsets keep the source in their context frames and
    ramp into the target after them; drawn otherwise, their context already shows the edit."""
    starting = (TASKS.index("style"), TASKS.index("body_part"))
    for share in (1.0, 0.0):
        b = WindowSampler(synthetic_cache, seed=3, mcm_ratio=0.5, onset_share=share).sample(64)
        # (a donor part can match its base, a standing kick's legs on a standing wave: no edit)
        edited = (b["target"] - b["source"]).abs().amax((1, 2)) > 1e-3
        rows = torch.isin(b["task"], torch.tensor(starting)) & edited
        src, tgt = b["source"][rows], b["target"][rows]
        context_moved = (tgt[:, :CONTEXT] - src[:, :CONTEXT]).abs().amax((1, 2))
        assert int(rows.sum()) >= 10 and bool(((tgt[:, -1] - src[:, -1]).abs().amax(-1) > 1e-3).all())
        if share:
            assert float(context_moved.max()) < 1e-5
        else:
            assert float(context_moved.min()) > 1e-3


def test_the_style_measure_sees_a_walk_the_same_wherever_it_is_and_however_it_faces():
    """Heading-free, floor-relative, size-normalized: a walk turned, moved, lifted and scaled
    has the same features (what a turning walk or a stage-height rig needs)."""
    from refit_addon.core.procedural import walk_keypoints
    from refit_addon.training.style_measure import WINDOW, window_features

    walk = walk_keypoints(50, fps=10.0).astype(np.float64)
    turned = walk @ _rot("Z", np.radians(130)).T * 1.2 + np.array([3.0, -2.0, 0.7])
    plain, moved = window_features(walk), window_features(turned)
    assert plain.shape == (3, len(plain[0])) and len(walk) - WINDOW == 20
    np.testing.assert_allclose(moved, plain, atol=1e-9)


def test_the_style_measures_evidence_adds_up_to_its_verdict(synthetic_cache):
    """evidence(): posture, spread, limb speed and travel together are the whole logit
    difference the measure sees between a style and normal (evaluate_phrasings.py's breakdown)."""
    from refit_addon.training.style_measure import FEATURE_GROUPS, STYLES, StyleMeasure, window_features, walk_takes

    measure = StyleMeasure.train(synthetic_cache)
    covered = np.concatenate([np.arange(len(measure.mean))[g] for g in FEATURE_GROUPS.values()])
    assert np.array_equal(np.sort(covered), np.arange(len(measure.mean)))          # the groups split the features
    for clip, motion in walk_takes(synthetic_cache, "train"):
        z = (window_features(motion) - measure.mean) / measure.scale @ measure.weight + measure.bias
        old, normal = STYLES.index("elderly"), STYLES.index("normal")
        evidence = measure.evidence(motion, "elderly")
        assert sum(evidence.values()) == pytest.approx(float((z[:, old] - z[:, normal]).mean())
                                                       - (measure.bias[old] - measure.bias[normal]), abs=1e-9)
        assert (sum(evidence.values()) > 0) == (clip.style == "elderly")       # it tells the two apart


def test_the_style_measure_names_every_held_out_real_take(real_cache):
    """Trained on the train split only; the val and test splits' real walks are all named right."""
    from refit_addon.training.style_measure import STYLES, StyleMeasure, walk_takes

    measure = StyleMeasure.train(real_cache)
    for split in ("val", "test"):
        takes = list(walk_takes(real_cache, split))
        assert {c.style for c, _ in takes} == set(STYLES)
        wrong = [(c.name, measure.style(m)) for c, m in takes if measure.style(m) != c.style]
        assert not wrong, wrong


@pytest.mark.parametrize("text, style", [("walk in a masculine way", "masculine"), ("walk like a woman", "feminine")])
def test_the_demos_style_instruction_moves_its_walk_toward_that_style(real_cache, text, style):
    """scripts/demo_style.py's figure: on the demo walk's last range, "walk in a masculine way"
    (the demo's default) and its opposite turn a walk the measure reads as another style into
    one it reads as the style asked for, by at least 1 log-probability over the next style,
    with the shipped model and the demo's seed."""
    from refit_addon.core import engine
    from refit_addon.core.procedural import walk_keypoints
    from refit_addon.training.style_measure import STYLES, StyleMeasure

    measure = StyleMeasure.train(real_cache)
    walk = walk_keypoints(150, fps=30.0).astype(np.float32)
    edits = [(19, 69, "raise the right hand higher"), (70, 149, text)]
    edited = engine.default_editor().edit(walk, 30.0, edits, sampler="ddim", seed=0, continue_path=True)
    asked = STYLES.index(style)
    before, after = (measure.log_probabilities(m[70:], fps=30.0) for m in (walk, edited))
    assert before.argmax() != asked
    assert after.argmax() == asked and after[asked] >= np.sort(after)[-2] + 1


def test_style_edits_of_held_out_walks_read_as_their_style(real_cache):
    """evaluate_phrasings.py's figure in small: six held-out normal walks, edited whole, read as
    feminine and as masculine when asked (the engine of 2026-12-17, whose styles got a third of
    w everywhere, reached these two styles in 24% and 36% of the table's edits)."""
    from refit_addon.core import engine
    from refit_addon.training.style_measure import StyleMeasure, walk_takes

    measure = StyleMeasure.train(real_cache)
    walks = [m.astype(np.float32) for c, m in walk_takes(real_cache, "test") if c.style == "normal"][:6]
    editor = engine.default_editor()
    for text, style in (("walk like a woman", "feminine"), ("walk in a masculine way", "masculine")):
        read = [measure.style(editor.edit(m, 10.0, [(0, len(m) - 1, text)], sampler="ddim")) for m in walks]
        assert read.count(style) >= 5, (text, read)


def test_style_fit_sees_what_the_instruction_tells_the_shipped_network(real_cache):
    """scripts/style_fit.py's figure: on training style windows whose context is the source's
    (where an edit begins), the shipped network's prediction at the noisiest step explains a
    share of the change with the instruction and none of it with the null text."""
    import importlib.util

    from refit_addon.core import engine
    from refit_addon.training.style_measure import STYLES

    spec = importlib.util.spec_from_file_location("style_fit", Path(__file__).parents[1] / "scripts" / "style_fit.py")
    style_fit = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(style_fit)
    editor = engine.default_editor()
    sampler, pair, start = style_fit.style_windows(real_cache, "train", 60, editor.window, seed=0)
    windows, told, untold = style_fit.fit_table(editor, sampler, pair, start, onset=1.0, seed=0)["all"]
    assert windows == 60
    assert abs(untold) < 0.05 and told > untold + 0.2
    ceiling = style_fit.takes_ceiling(editor, sampler, pair, start)   # the takes differ: below 1
    assert set(ceiling) <= {"all", *STYLES[1:]} and 0.3 < ceiling["all"] < 0.95


def test_real_cache_style_paces_are_the_shipped_table_s(real_cache):
    """The styles' paces come from the split's real walks: elderly slower, active and youthful
    faster than normal; dataset-1's styles (one or two walks each) get none; the shipped
    known-instruction table holds the instructions, paces, default-amount marks and amounts the
    export computes from this cache (a speed's its rate: "move in slow motion" 0.5x)."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    from export_instructions import known_instructions, style_paces

    from refit_addon.core.understanding import KnownInstructions

    paces = style_paces(real_cache)
    assert paces["elderly"] < 0.75 and paces["active"] > 1.15 and paces["youthful"] > 1.05
    assert not {"sad", "proud", "old", "angry"} & set(paces)
    kinds, per_text, _, defaults, amounts = known_instructions(REAL_CACHE)
    table = KnownInstructions.load()
    assert set(table.texts) == set(kinds)      # what the train split draws, and nothing else
    shipped = dict(zip(table.texts, table.paces))
    assert all(shipped[t] == pytest.approx(p, rel=1e-6) for t, p in list(per_text.items())[::97])
    assert {t for t, d in zip(table.texts, table.defaults) if d} == defaults
    assert {t: a for t, a in zip(table.texts, table.asked_amounts) if a == a} == pytest.approx(amounts)
    assert amounts["move in slow motion"] == 0.5 and amounts["move a lot faster"] == 2.0
    assert all(p == 1.0 for t, p in shipped.items() if t not in per_text)
    assert min(per_text.values()) < 0.75 < 1.15 < max(per_text.values())


def test_body_part_edits_of_held_out_segments_reach_the_donors_action(real_cache):
    """evaluate_phrasings.py's body-part figure in small: test-split wave and raise segments,
    each transplanted onto a base clip (``evaluation.body_part_triplet``), edited with a training
    instruction of their action, mostly end nearer the donor's pose than the source's (measured
    6 and 4 of 6); the target itself does, the source does not."""
    from refit_addon.core import engine
    from refit_addon.training.evaluation import body_part_triplet
    from refit_addon.training.metrics import part_success
    from refit_addon.training.sampler import WindowSampler

    sampler = WindowSampler(real_cache, "test", mcm_ratio=0.0, seed=0, normalize=False)
    rng = np.random.default_rng(0)
    editor = engine.default_editor()
    for action, side, text in (("wave", "right", "wave the right hand"), ("raise", "left", "raise the left hand")):
        segments = [k for k, seg in enumerate(sampler.segments) if seg[3:] == (action, side)][:6]
        reached = []
        for k in segments:
            triplet = body_part_triplet(sampler, k, rng, likeliest=True)
            assert part_success(triplet, triplet.target) and not part_success(triplet, triplet.source)
            assert (triplet.mask > 0).sum() < len(triplet.mask)      # a part, not the whole body
            edited = editor.edit(triplet.source.astype(np.float32), 10.0, [(0, len(triplet.source) - 1, text)],
                                 sampler="ddim")
            reached.append(part_success(triplet, edited))
        assert len(segments) == 6 and sum(reached) >= 4, (text, reached)


def test_the_known_instructions_are_the_ones_the_train_split_draws(real_cache):
    """The train split's sampler draws no punch (its only donors are test and val clips), so
    the known-instruction table has none: ReFit does not claim to know an instruction its
    network never trained on; the test split's sampler would draw one."""
    from refit_addon.core.understanding import KnownInstructions
    from refit_addon.training.sampler import WindowSampler

    train = WindowSampler(real_cache, "train", normalize=False).drawn_cases()
    test = WindowSampler(real_cache, "test", normalize=False).drawn_cases()
    assert ("part", "punch", "left") in test and not any(c[:2] == ("part", "punch") for c in train)
    assert ("part", "wave", "right") in train and ("keep",) in train
    known = KnownInstructions.load()
    assert "a punch" not in known.asks and "punch with the left arm" not in known.row


def test_evaluate_reports_held_out_phrasings_beside_training_ones(real_cache):
    """scripts/evaluate.py --phrasings: evaluate_phrasings.py's tables, here the body parts on
    one segment per action: a row per action the split has donors of, training against
    held-out phrasings, and the actions it has none of named."""
    import importlib.util

    from refit_addon.core.engine import EDITOR_PATH, default_editor

    spec = importlib.util.spec_from_file_location("evaluate", Path(__file__).parents[1] / "scripts" / "evaluate.py")
    evaluate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(evaluate)
    lines, results = evaluate.held_out_phrasings(real_cache, default_editor(), EDITOR_PATH, "test", 0,
                                                 "--only", "parts", "--clips", "1")
    assert set(results) == {"parts"} and "## Body parts" in lines
    rows = {line.split(" | ")[0][2:] for line in lines if line.startswith("| ") and "%" in line}
    assert {"wave right", "raise left", "bow", "all"} <= rows
    assert {r["group"] for r in results["parts"]} == {"training", "held-out"}
    assert any("No test-split donor segment for: punch right" in line for line in lines)
