"""Which parts an instruction moves (the shipped part predictor) and holding the others."""

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core.canonical import yaw_matrix
from refit_addon.core.parts import (RESTYLE, UNFAMILIAR, PartPredictorConfig, hold_parts, load_part_predictor,
                                    moves_from_probabilities, read_instructions)
from refit_addon.core.procedural import walk_keypoints
from refit_addon.core.canonical import blender_to_model
from refit_addon.core.text import TextEncoder, mirror_text
from refit_addon.training.parts import case_group, case_mask, covering_subset, train_part_predictor


@pytest.fixture(scope="module")
def motions():
    source = blender_to_model(walk_keypoints(40, fps=10.0))
    rng = np.random.default_rng(0)
    edited = source + rng.normal(0, 0.05, source.shape)
    return source, edited


def test_all_moved_is_the_edit_and_all_held_is_the_source(motions):
    source, edited = motions
    ones, zeros = np.ones(source.shape[:2]), np.zeros(source.shape[:2])
    np.testing.assert_allclose(hold_parts(source, edited, ones), edited, atol=1e-12)
    np.testing.assert_allclose(hold_parts(source, edited, zeros), source, atol=1e-12)


def test_a_moved_arm_keeps_its_bones_and_the_rest_is_the_source(motions):
    source, edited = motions
    arm = kp.part_mask("right_arm") > 0
    out = hold_parts(source, edited, np.broadcast_to(arm, source.shape[:2]).astype(float))
    np.testing.assert_allclose(out[:, ~arm], source[:, ~arm], atol=1e-12)
    parents = np.array(kp.KEYPOINT_PARENTS)
    for j in np.flatnonzero(arm):
        np.testing.assert_allclose(out[:, j] - out[:, parents[j]], edited[:, j] - edited[:, parents[j]], atol=1e-12)
    assert np.abs(out[:, arm] - source[:, arm]).max() > 0.01


def test_held_parts_turn_with_an_edited_pelvis(motions):
    """Legs that turn the body 40 degrees carry the held upper body round with them: when the
    edit is the source turned about the pelvis, holding the upper body changes nothing."""
    source, _ = motions
    turn = yaw_matrix(np.full(len(source), np.radians(40)))
    pelvis = source[:, :1]
    edited = np.einsum("tij,tkj->tki", turn, source - pelvis) + pelvis
    lower = kp.part_mask("lower_body")
    out = hold_parts(source, edited, np.broadcast_to(lower, source.shape[:2]))
    np.testing.assert_allclose(out, edited, atol=1e-9)


def test_moves_are_described_by_part():
    from refit_addon.core.parts import describe_moves

    assert describe_moves(kp.part_mask("right_arm")) == "the right arm"
    assert describe_moves(kp.part_mask("both_arms")) == "both arms"
    assert describe_moves(kp.part_mask("upper_body")) == "the torso and head and both arms"
    assert describe_moves(kp.part_mask("lower_body")) == "both legs"
    assert describe_moves(np.maximum(kp.part_mask("left_leg"), kp.part_mask("torso_head"))) == \
        "the torso and head and the left leg"
    assert describe_moves(np.ones(kp.NUM_KEYPOINTS)) == "the whole body"


def test_case_masks_are_the_samples_masks():
    assert case_mask(("keep",)) is None
    assert case_mask(("style", "old", "happy", "walk")).min() == 1.0
    wave = case_mask(("part", "bye", "right"))          # the arm, or 30% of the time the upper body
    assert wave[kp.part_mask("right_arm") > 0].min() == pytest.approx(1.0)
    assert wave[kp.KEYPOINT_INDEX["neck"]] == pytest.approx(0.3)
    assert wave[kp.part_mask("lower_body") > 0].max() == 0.0
    assert case_mask(("fine", "speed", 0.5, "")).min() == 1.0
    assert case_group(("fine", "speed", 0.5, "")) == "speed"
    assert case_group(("style", "old", "happy", "walk")) == "style"
    assert case_group(("fine", "arm_raise", 30.0, "left")) == case_group(("part", "bye", "right")) == "scaled"


def test_training_fits_masks():
    g = torch.Generator().manual_seed(0)
    text = torch.nn.functional.normalize(torch.randn(3, 384, generator=g), dim=-1)
    masks = np.stack([kp.part_mask("left_arm"), kp.part_mask("lower_body"), np.ones(kp.NUM_KEYPOINTS, np.float32)])
    restyles = np.array([[0.0], [0.0], [1.0]], np.float32)          # the third restyles
    targets = torch.from_numpy(np.concatenate([masks, restyles], axis=1))
    model = train_part_predictor(text, targets, steps=300, batch=3, config=PartPredictorConfig(hidden=32))
    p = model.probabilities(text)
    np.testing.assert_array_equal(moves_from_probabilities(p[:, :RESTYLE]), masks)
    np.testing.assert_array_equal(p[:, RESTYLE] > 0.5, restyles[:, 0] > 0.5)


@pytest.fixture(scope="module")
def shipped():
    model, meta = load_part_predictor()
    assert meta["text_encoder"] == TextEncoder.ENCODER_ID
    return model, TextEncoder()


def test_styles_and_speeds_are_read_as_restyling(shipped):
    _, restyles = read_instructions(*shipped, ["do it slower", "speed it up", "walk faster", "half the speed",
                                               "walk like an old man", "do it in a feminine way",
                                               "move as if exhausted"])
    assert restyles.min() == 1.0
    _, scaled = read_instructions(*shipped, ["raise the right hand higher", "swing the arms less", "crouch lower",
                                             "kick higher", "look to the right", "wave hello with the right hand"])
    assert scaled.max() == 0.0


def _moves(shipped, text):
    return read_instructions(*shipped, [text])[0][0]


def test_mirrored_instructions_hold_mirrored_parts(shipped):
    texts = ["raise the left arm", "Raise the LEFT hand higher", "wave with the right hand", "bend forward"]
    moves, _ = read_instructions(*shipped, texts)
    mirrored, _ = read_instructions(*shipped, [mirror_text(t.lower()) for t in texts])
    np.testing.assert_allclose(mirrored, moves[:, kp.MIRROR_PERMUTATION], atol=1e-6)   # batch padding: 1e-7
    forward = moves[3]
    np.testing.assert_allclose(forward, forward[kp.MIRROR_PERMUTATION], atol=1e-12)   # no side: both alike


@pytest.mark.parametrize("text, moved", [
    ("raise the right arm", "right_arm"),
    ("lift the left arm by 30 degrees", "left_arm"),
    ("look to the left", "torso_head"),
    ("swing the arms more", "both_arms"),
])
def test_a_training_instruction_moves_its_part_and_holds_the_rest(shipped, text, moved):
    moves = _moves(shipped, text)
    part = kp.part_mask(moved) > 0
    assert moves[part].min() == 1.0 and moves[~part].max() == 0.0


@pytest.mark.parametrize("text, moved, held", [
    ("raise the right hand higher", "right_arm", "lower_body"),
    ("lift your left arm a bit more", "left_arm", "lower_body"),
    ("look down", "torso_head", "lower_body"),
])
def test_a_new_phrasing_keeps_its_edit(shipped, text, moved, held):
    """Unlike the templates, the vector is less certain: the named part must still move fully
    (a held part would lose the user's edit); the clearly unnamed legs stay (mostly) held."""
    moves = _moves(shipped, text)
    assert moves[kp.part_mask(moved) > 0].min() >= 0.99
    assert moves[kp.part_mask(held) > 0].max() <= 0.25


@pytest.mark.parametrize("text", ["walk like an old man", "walk slower", "walk like a zombie"])
def test_a_whole_body_instruction_moves_everything(shipped, text):
    assert _moves(shipped, text).min() == 1.0


@pytest.mark.parametrize("text", ["move like a robot", "limp on the left leg", "nod the head"])
def test_an_instruction_unlike_the_training_ones_moves_everything(shipped, text):
    """Unfamiliar text (nearest training instruction under UNFAMILIAR) is not held at all:
    alone, the predictor read "move like a robot" as "both legs"."""
    model, encoder = shipped
    assert model.familiarity(torch.from_numpy(encoder.encode([text])))[0] < UNFAMILIAR
    assert _moves(shipped, text).min() == 1.0


def test_training_instructions_are_familiar(shipped):
    model, encoder = shipped
    familiarity = model.familiarity(torch.from_numpy(encoder.encode(
        ["raise the right arm", "lean back a little", "walk like an old person", "kick with the left leg"])))
    assert familiarity.min() >= 0.9


def test_the_covering_subset_leaves_no_vector_alone():
    g = torch.Generator().manual_seed(1)
    base = torch.nn.functional.normalize(torch.randn(20, 384, generator=g), dim=-1)
    near = torch.nn.functional.normalize(base.repeat(10, 1) + 0.01 * torch.randn(200, 384, generator=g), dim=-1)
    kept = covering_subset(near, similarity=0.9)
    assert 20 <= len(kept) < 60
    assert (near @ near[kept].T).max(dim=1).values.min() >= 0.9


def test_edited_upper_body_bones_get_the_sources_lengths_and_the_ankles_stay():
    """A stretched forearm and a shrunk neck come back to the source's lengths, pointing the
    edit's way; the ankles keep the edit's keypoints (the foot lock places them); an unchanged
    edit is the source."""
    from refit_addon.core.parts import with_source_bone_lengths
    from refit_addon.core.procedural import walk_keypoints

    source = walk_keypoints(20, fps=30.0).astype(np.float64)
    i = kp.KEYPOINT_INDEX
    edited = source.copy()
    below = [i[n] for n in ("right_wrist", "right_index1", "right_ring1")]
    edited[:, below] += 0.4 * (source[:, [i["right_wrist"]]] - source[:, [i["right_elbow"]]])   # forearm x1.4
    edited[:, i["left_ankle"]] += [0.05, 0.0, 0.0]
    out = with_source_bone_lengths(source, edited)
    length = lambda x, a, b: np.linalg.norm(x[:, i[a]] - x[:, i[b]], axis=-1)  # noqa: E731
    np.testing.assert_allclose(length(out, "right_wrist", "right_elbow"), length(source, "right_wrist", "right_elbow"))
    direction = lambda x: (x[:, i["right_wrist"]] - x[:, i["right_elbow"]]) / length(x, "right_wrist", "right_elbow")[:, None]  # noqa: E731
    np.testing.assert_allclose(direction(out), direction(edited), atol=1e-9)
    np.testing.assert_allclose(out[:, i["left_ankle"]], edited[:, i["left_ankle"]])
    np.testing.assert_allclose(with_source_bone_lengths(source, source), source, atol=1e-12)


def test_a_leg_keeps_the_edits_hip_and_ankle_and_gets_the_source_thigh_and_shin_at_the_knee():
    """A shin the edit shortened (the hip-to-ankle distance the source's leg can span) is made
    the source's length by bending the knee the edit's way; hips, ankles and feet stay where
    the edit put them, and a stretched leg is straightened towards its ankle."""
    from refit_addon.core.parts import with_source_bone_lengths
    from refit_addon.core.procedural import walk_keypoints

    source = walk_keypoints(20, fps=30.0).astype(np.float64)
    i = kp.KEYPOINT_INDEX
    hip, knee, ankle = i["left_hip"], i["left_knee"], i["left_ankle"]
    length = lambda x, a, b: np.linalg.norm(x[:, a] - x[:, b], axis=-1)  # noqa: E731
    edited = source.copy()
    below = [ankle, i["left_foot"]]
    edited[:, below] += 0.1 * (edited[:, [knee]] - edited[:, [ankle]])          # the shin 10% shorter
    out = with_source_bone_lengths(source, edited)
    np.testing.assert_allclose(length(out, hip, knee), length(source, hip, knee), atol=1e-9)
    np.testing.assert_allclose(length(out, knee, ankle), length(source, knee, ankle), atol=1e-9)
    np.testing.assert_array_equal(out[:, [hip, ankle, i["left_foot"]]], edited[:, [hip, ankle, i["left_foot"]]])
    ahead = lambda x: ((x[:, knee] - x[:, hip]) * (x[:, ankle] - x[:, hip])).sum(-1)  # noqa: E731
    bent = np.cross(out[:, knee] - out[:, hip], out[:, ankle] - out[:, hip])
    same_side = (bent * np.cross(source[:, knee] - source[:, hip], source[:, ankle] - source[:, hip])).sum(-1)
    assert (same_side > 0).all() and (ahead(out) > 0).all()                     # bent the edit's way
    assert (length(out, hip, ankle) < length(source, hip, knee) + length(source, knee, ankle)).all()
    stretched = source.copy()
    stretched[:, below] -= 0.5 * (source[:, [knee]] - source[:, [ankle]])       # past the leg's reach
    out = with_source_bone_lengths(source, stretched)
    np.testing.assert_allclose(length(out, hip, knee), length(source, hip, knee), atol=1e-6)
    reach = (stretched[:, ankle] - stretched[:, hip]) / length(stretched, hip, ankle)[:, None]
    np.testing.assert_allclose((out[:, knee] - out[:, hip]) / length(out, hip, knee)[:, None], reach, atol=1e-3)
