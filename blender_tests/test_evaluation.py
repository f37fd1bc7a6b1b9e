"""The benchmark's measuring tools: metrics on motions with known answers, the inpainting
baseline's masking, the retrieval encoder's contract. Tiny random models, no data needed."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core.canonical import NormalizationStats
from refit_addon.core.diffusion import SchedulerConfig
from refit_addon.core.engine import Editor, save_editor
from refit_addon.core.model import BodyPartCoordinator, MotionDenoiser
from refit_addon.core.procedural import walk_keypoints
from refit_addon.training import metrics
from refit_addon.training.evaluation import AdjustmentSpec, Triplet
from refit_addon.training.inpainting import inpaint
from refit_addon.training.retrieval import EncoderConfig, MotionEmbedder, MotionEncoder, augment, info_nce

STATS = NormalizationStats(np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.8, 1.0]))
LEFT_FOOT, RIGHT_FOOT = metrics.FEET


@pytest.fixture(scope="module")
def walk10():
    return walk_keypoints(60, fps=10.0).astype(np.float64)


def _feet_motion(height, speed_ms, frames=21, fps=10.0):
    """Body 1 m up; the left foot at ``height`` sliding along x at ``speed_ms``; the right foot lifted."""
    x = np.ones((frames, kp.NUM_KEYPOINTS, 3))
    x[:, RIGHT_FOOT, 2] = 0.3
    x[:, LEFT_FOOT, 2] = height
    x[:, LEFT_FOOT, 0] = np.arange(frames) * speed_ms / fps
    return x


# -- metrics ----------------------------------------------------------------------------------


def test_mpjpe_counts_only_the_chosen_joints():
    a = np.zeros((5, kp.NUM_KEYPOINTS, 3))
    b = a.copy()
    b[:, 3] = [0.06, 0.08, 0.0]                      # 10 cm on joint 3
    only3 = np.arange(kp.NUM_KEYPOINTS) == 3
    assert metrics.mpjpe_cm(a, b, only3) == pytest.approx(10.0)
    assert metrics.mpjpe_cm(a, b, ~only3) == 0.0
    assert metrics.mpjpe_cm(a, b) == pytest.approx(10.0 / kp.NUM_KEYPOINTS)
    assert np.isnan(metrics.mpjpe_cm(a, b, np.zeros(kp.NUM_KEYPOINTS, bool)))


def test_foot_skating_needs_ground_contact_and_speed():
    assert metrics.foot_skating_ratio(_feet_motion(0.02, 1.0)) == 1.0     # on the ground, 1 m/s
    assert metrics.foot_skating_ratio(_feet_motion(0.02, 0.3)) == 0.0     # on the ground, slow
    assert metrics.foot_skating_ratio(_feet_motion(0.20, 1.0)) == 0.0     # fast but lifted
    half = _feet_motion(0.02, 1.0)
    half[10:, LEFT_FOOT, 0] = half[10, LEFT_FOOT, 0]                       # slides, then plants
    assert metrics.foot_skating_ratio(half) == pytest.approx(0.5)          # 20 of 40 steps at 20 fps


def test_jitter_ratio_is_one_for_the_same_motion_and_grows_with_noise(walk10):
    assert metrics.jitter_ratio(walk10, walk10) == pytest.approx(1.0)
    assert metrics.jitter_ratio(2 * walk10 + 5.0, walk10) == pytest.approx(2.0)   # twice every acceleration
    noisy = walk10 + np.random.default_rng(0).normal(0, 0.02, walk10.shape)
    assert metrics.jitter_ratio(noisy, walk10) > 1.1


def test_retrieval_ranks_and_recalls_on_known_similarities():
    keys = np.eye(4)
    queries = np.array([[1.0, 0, 0, 0],             # own key first: rank 0
                        [0.9, 0.5, 0, 0],           # key 0 first, own second: rank 1
                        [0.8, 0, 0.5, 0.7],         # keys 0 and 3 first: rank 2
                        [0, 0, 0, 1.0]])            # rank 0
    np.testing.assert_array_equal(metrics.retrieval_ranks(queries, keys), [0, 1, 2, 0])
    scores = metrics.retrieval_scores(queries, keys, batch=32)
    assert scores == pytest.approx({"R@1": 50.0, "R@2": 75.0, "R@3": 100.0, "AvgR": 1.75})
    # batches: 10 pairs in batches of 4 score the 8 of two full batches, each against its own batch
    e = np.random.default_rng(1).normal(size=(10, 8))
    assert metrics.retrieval_scores(e, e, batch=4) == {"R@1": 100.0, "R@2": 100.0, "R@3": 100.0, "AvgR": 1.0}


def test_frechet_distance_is_zero_for_one_set_and_the_squared_shift_for_a_moved_one():
    e = np.random.default_rng(2).normal(size=(40, 6))
    assert metrics.frechet_distance(e, e) == pytest.approx(0.0, abs=1e-6)
    shift = np.array([0.3, 0.0, -0.4, 0.0, 0.0, 0.0])
    assert metrics.frechet_distance(e, e + shift) == pytest.approx(0.25, abs=1e-6)


def test_fine_success_needs_the_asked_direction_and_half_the_amount(walk10):
    crouch = AdjustmentSpec("crouch", "", -0.2, (0, len(walk10)), -0.2)
    up = np.array([0.0, 0.0, 1.0])
    assert metrics.fine_success(crouch, walk10, walk10 - 0.15 * up)
    assert not metrics.fine_success(crouch, walk10, walk10 - 0.05 * up)      # too little
    assert not metrics.fine_success(crouch, walk10, walk10 + 0.15 * up)      # the wrong way
    # factors compare as log-ratios: 1.5x of a 2x request is enough, 1.2x is not
    moving = np.repeat(walk10[:1], 30, axis=0) + np.arange(30)[:, None, None] * np.array([0.1, 0, 0])
    faster = np.repeat(walk10[:1], 30, axis=0) + np.arange(30)[:, None, None] * np.array([0.15, 0, 0])
    slightly = np.repeat(walk10[:1], 30, axis=0) + np.arange(30)[:, None, None] * np.array([0.12, 0, 0])
    speed = AdjustmentSpec("speed", "", 2.0, (0, 30), 2.0)
    assert metrics.fine_success(speed, moving, faster)
    assert not metrics.fine_success(speed, moving, slightly)
    assert not metrics.fine_success(AdjustmentSpec("speed", "", 0.5, (0, 30), 0.5), moving, faster)


def test_part_success_needs_the_part_nearer_the_donors_pose_than_the_sources(walk10):
    """A body-part edit reaches its action when the part's pose, on the frames the target leaves
    the source, is nearer the target's than the source's: the target does, the source does not,
    a blend past half way does and one short of it does not, the rest of the body aside; where
    the body goes does not count (``pose_cm``)."""
    arm = kp.part_mask("right_arm")
    target = walk10.copy()
    target[20:40, arm > 0] += np.array([0.0, 0.0, 0.4])
    triplet = _triplet(walk10, target, arm, task="body_part")
    assert metrics.part_success(triplet, target) and not metrics.part_success(triplet, walk10)
    assert metrics.part_success(triplet, walk10 + 0.6 * (target - walk10))
    assert not metrics.part_success(triplet, walk10 + 0.4 * (target - walk10))
    others = walk10.copy()
    others[:, arm == 0] += np.array([0.0, 0.0, 0.3])      # only the part counts
    assert not metrics.part_success(triplet, others)
    moved = target + np.array([0.5, 0.2, 0.0])           # the same motion elsewhere on the floor
    moved[:, :, 2] = target[:, :, 2]
    assert metrics.part_success(triplet, moved)


def _triplet(source, target, mask=None, task="style"):
    mask = np.ones(kp.NUM_KEYPOINTS, np.float32) if mask is None else mask
    return Triplet(task, source.astype(np.float32), target.astype(np.float32), "walk like an old man", mask, False,
                   ("clip",))


def test_explained_share_is_one_for_the_change_zero_for_none_and_skips_the_context():
    rng = np.random.default_rng(0)
    change = rng.normal(size=(4, 16, 84))
    assert metrics.explained_share(change, change, 2) == pytest.approx(1.0)
    assert metrics.explained_share(np.zeros_like(change), change, 2) == pytest.approx(0.0)
    assert metrics.explained_share(change / 2, change, 2) == pytest.approx(0.75)
    wrong_context = change.copy()
    wrong_context[:, :2] = 0.0                      # only the new frames count
    assert metrics.explained_share(wrong_context, change, 2) == pytest.approx(1.0)
    assert metrics.explained_share(-change, change, 2) == pytest.approx(-3.0)


def test_edit_range_is_where_the_target_leaves_the_source(walk10):
    target = walk10.copy()
    target[12:30, kp.KEYPOINT_INDEX["right_wrist"], 2] += 0.1
    assert metrics.edit_range(_triplet(walk10, target)) == (12, 29)
    assert metrics.edit_range(_triplet(walk10, walk10)) == (0, len(walk10) - 1)


def test_score_of_the_unchanged_source(walk10):
    target = walk10.copy()
    target[:, kp.KEYPOINT_INDEX["right_wrist"], 2] += 0.1
    arm = kp.part_mask("right_arm")
    triplets = [_triplet(walk10, target, arm, "body_part")] * 3
    emb = np.random.default_rng(3).normal(size=(3, 8))
    out = metrics.score(triplets, [walk10] * 3, {"edited": emb, "source": emb, "target": emb + 1})
    assert out["keep_cm"] == pytest.approx(0.0, abs=1e-4) and out["jitter"] == pytest.approx(1.0, rel=1e-5)
    assert out["edit_cm"] == pytest.approx(10.0 / arm.sum(), rel=1e-5)   # one of the arm's joints is 10 cm off
    assert out["E2S"]["R@1"] == 100.0 and np.isnan(out["success"])
    assert out["pose_cm"] == pytest.approx(out["edit_cm"], rel=1e-5)   # the pelvis is where it was
    assert out["edit_cm_each"] == pytest.approx([10.0 / arm.sum()] * 3, rel=1e-5)
    assert out["pose_cm_each"] == pytest.approx(out["edit_cm_each"], rel=1e-5)


def test_paired_difference_sees_a_small_gain_that_the_spread_of_means_hides():
    source = np.array([4.0, 118.0, 30.0, 9.0])         # triplets' errors far apart, as in style
    edited = source - [1.0, 1.2, 0.8, 1.0]
    mean, se = metrics.paired_difference(edited, source)
    assert mean == pytest.approx(-1.0)
    assert se == pytest.approx(np.std([1.0, 1.2, 0.8, 1.0], ddof=1) / 2)
    assert abs(mean) > 5 * se and abs(mean) < 0.05 * source.std()


def test_pose_error_leaves_out_where_the_body_goes(walk10):
    shifted = walk10 + [0.3, -0.2, 0.0]                  # the same motion 36 cm away
    assert metrics.mpjpe_cm(shifted, walk10) == pytest.approx(36.06, abs=0.01)
    assert metrics.pose_cm(shifted, walk10) == pytest.approx(0.0, abs=1e-6)
    raised = walk10 + [0.0, 0.0, 0.1]                    # height is pose: a crouch must count
    assert metrics.pose_cm(raised, walk10) == pytest.approx(10.0, rel=1e-6)


# -- inpainting baseline ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def editor(tmp_path_factory, tiny_config):
    torch.manual_seed(0)
    cfg = tiny_config
    path = tmp_path_factory.mktemp("editor") / "tiny.safetensors"
    save_editor(path, MotionDenoiser(cfg), BodyPartCoordinator(cfg), STATS, SchedulerConfig(), window=16, context=2,
                fp16=False)
    return Editor(path)


def test_inpainting_holds_the_joints_outside_the_mask_until_released(editor, walk10):
    mask = kp.part_mask("right_arm")            # includes the right shoulder, so later windows are placed
    held = mask == 0                            # by a context whose facing the edit changed
    edits = [(0, len(walk10) - 1, "raise the right arm")]   # 60 frames: five windows
    strict = inpaint(editor, walk10, 10.0, edits, mask, sampler="ddim", release_steps=0, foot_lock=False)
    np.testing.assert_allclose(strict[:, held], walk10[:, held], atol=1e-5)
    assert np.abs(strict[10:50, ~held] - walk10[10:50, ~held]).max() > 1e-3    # the arm was generated
    released = inpaint(editor, walk10, 10.0, edits, mask, sampler="ddim", release_steps=100)
    assert np.abs(released[10:50, held] - walk10[10:50, held]).max() > 1e-3


# -- retrieval encoder ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def embedder():
    torch.manual_seed(0)
    return MotionEmbedder(MotionEncoder(EncoderConfig(width=32, dim=16)), STATS)


def test_embeddings_are_unit_deterministic_and_take_any_length(embedder, walk10):
    motions = [walk10, walk10[:10], walk10[5:45]]     # 10 frames: shorter than one window
    a = embedder.embed(motions)
    assert a.shape == (3, 16)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(a, embedder.embed(motions))
    assert not np.allclose(a[0], a[1])


def test_embedding_ignores_where_the_motion_happens(embedder, walk10):
    turned = walk10 @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T + [3.0, -2.0, 0.0]
    np.testing.assert_allclose(embedder.embed([turned]), embedder.embed([walk10]), atol=1e-5)


def test_saved_encoder_embeds_like_the_original(embedder, walk10, tmp_path):
    embedder.save(tmp_path / "enc.safetensors")
    loaded = MotionEmbedder.load(tmp_path / "enc.safetensors")
    assert loaded.encoder.config == embedder.encoder.config
    np.testing.assert_allclose(loaded.embed([walk10]), embedder.embed([walk10]), atol=2e-2)   # fp16 weights


def test_augment_is_the_identity_at_zero_strength_and_info_nce_prefers_matches():
    windows = torch.randn(4, 16, kp.NUM_KEYPOINTS, 3, dtype=torch.float64)
    g = torch.Generator().manual_seed(0)
    torch.testing.assert_close(augment(windows, g, speed=0.0, scale=0.0, noise_m=0.0), windows)
    assert not torch.allclose(augment(windows, g), windows)
    e = torch.nn.functional.normalize(torch.randn(8, 16), dim=-1)
    assert info_nce(e, e, 0.1) < info_nce(e, e.roll(1, dims=0), 0.1)


def test_the_coordinator_ablation_row_leaves_the_editor_whole(editor, walk10):
    spec = importlib.util.spec_from_file_location("evaluate", Path(__file__).parents[1] / "scripts" / "evaluate.py")
    evaluate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(evaluate)
    rows = evaluate.methods(editor, ["ddpm"], None, 3.0, no_coordinator=True)
    triplet = Triplet("body_part", walk10, walk10, "raise the right arm", kp.part_mask("right_arm"), True, ())
    edits = [(0, 29, triplet.text)]
    full, ablated = (rows[name](triplet, edits, 0).joints for name in ("ReFit (ddpm)", "ReFit (ddpm, no coordinator)"))
    assert editor.coordinator is not None                          # the ablation is a copy
    assert np.abs(full - ablated).max() > 1e-6                      # the coordinator pushed the full row
    np.testing.assert_array_equal(ablated[30:], walk10[30:].astype(np.float32))   # outside the edit: the source
    each = {"edit_cm_each": [1.0, 2.0], "keep_cm_each": [0.0, 0.0]}
    less = {"edit_cm_each": [0.5, 1.5], "keep_cm_each": [0.0, 0.0]}
    results = {evaluate.SOURCE: {"fine": each}, "ReFit (ddpm)": {"fine": each},
               "ReFit (ddpm, no coordinator)": {"fine": less}}
    assert "ReFit (ddpm, no coordinator) − ReFit (ddpm): -0.50 ± 0.00" in evaluate._differences(results, "fine")
