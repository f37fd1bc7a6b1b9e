"""Model space (refit_addon.core.canonical): axes, canonical segments, stitching, scaling, resampling."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from refit_addon.core import keypoints as kp
from refit_addon.core.canonical import (
    STITCH_JOINTS, NormalizationStats, SegmentTransform, align_to, blender_to_model, canonicalize_segment, facing_angle,
    kabsch_yaw, model_to_blender, resample, resample_quaternions, yaw_matrix,
)
from refit_addon.core.rotations import axis_angle_to_matrix, matrix_to_quaternion, quaternion_to_matrix
from refit_addon.core.skeleton import refit_rest_keypoints

PELVIS = kp.KEYPOINT_INDEX["pelvis"]


def _walking_keypoints(n_frames: int = 40, seed: int = 0) -> np.ndarray:
    """(T, 28, 3) model-space keypoints: the ReFit rest body walking +Z with a little jitter."""
    rng = np.random.default_rng(seed)
    rest = blender_to_model(refit_rest_keypoints())
    steps = np.arange(n_frames)[:, None, None] * np.array([0.0, 0.0, 0.04])
    return rest[None] + steps + rng.normal(scale=0.01, size=(n_frames, kp.NUM_KEYPOINTS, 3))


def _random_transform(rng) -> SegmentTransform:
    return SegmentTransform(float(rng.uniform(-np.pi, np.pi)), np.array([rng.normal() * 3, 0.0, rng.normal() * 3]))


def _angle_difference(a, b):
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def test_blender_and_model_axes():
    np.testing.assert_array_equal(blender_to_model([0.0, -1.0, 0.0]), [0, 0, 1])  # facing -Y -> +Z
    np.testing.assert_array_equal(blender_to_model([0.0, 0.0, 1.0]), [0, 1, 0])   # Z up -> Y up
    np.testing.assert_array_equal(blender_to_model([1.0, 0.0, 0.0]), [1, 0, 0])   # left stays +X
    x = np.random.default_rng(0).normal(size=(5, 28, 3))
    np.testing.assert_array_equal(model_to_blender(blender_to_model(x)), x)


def test_facing_angle_of_rest_body_and_turned_bodies():
    rest = blender_to_model(refit_rest_keypoints())
    assert abs(facing_angle(rest)) < 1e-9
    yaws = np.array([0.3, -1.2, 2.5, -3.0, np.pi / 2])
    turned = rest @ yaw_matrix(yaws).transpose(0, 2, 1)  # (5, 28, 3)
    assert _angle_difference(facing_angle(turned), yaws).max() < 1e-9
    np.testing.assert_allclose(yaw_matrix(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-12)  # +Z -> +X


def test_canonicalize_then_inverse_is_identity_under_random_yaw_and_translation():
    rng = np.random.default_rng(1)
    walk = _walking_keypoints()
    reference, _ = canonicalize_segment(walk)
    for _ in range(5):
        placed = _random_transform(rng).apply(walk)
        canonical, transform = canonicalize_segment(placed)
        np.testing.assert_allclose(canonical[0, PELVIS, [0, 2]], 0.0, atol=1e-12)
        np.testing.assert_allclose(canonical[0, PELVIS, 1], placed[0, PELVIS, 1], atol=1e-12)  # height kept
        assert abs(facing_angle(canonical[0])) < 1e-9
        np.testing.assert_allclose(transform.inverse(canonical), placed, atol=1e-12)
        np.testing.assert_allclose(canonical, reference, atol=1e-9)  # placement is forgotten


def test_kabsch_yaw_recovers_a_known_transform_exactly():
    rng = np.random.default_rng(2)
    for n_points in (3, 50):
        src = rng.normal(size=(n_points, 3))
        truth = _random_transform(rng)
        found = kabsch_yaw(src, truth.apply(src))
        assert _angle_difference(found.yaw, truth.yaw) < 1e-12
        np.testing.assert_allclose(found.translation, truth.translation, atol=1e-12)


def test_kabsch_yaw_under_noise_and_ignores_height():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(200, 3))
    truth = _random_transform(rng)
    dst = truth.apply(src) + rng.normal(scale=0.01, size=src.shape) + [0.0, 0.7, 0.0]
    found = kabsch_yaw(src, dst)
    assert _angle_difference(found.yaw, truth.yaw) < 5e-3
    np.testing.assert_allclose(found.translation, truth.translation, atol=5e-3)
    assert found.translation[1] == 0.0  # stitching never moves the body up or down


def test_align_to_stitches_a_canonical_segment_back():
    rng = np.random.default_rng(4)
    walk = _random_transform(rng).apply(_walking_keypoints())
    second = walk[20:36]
    canonical, _ = canonicalize_segment(second)
    for prev_points, index in [(walk[20], 0), (walk[21, list(STITCH_JOINTS)], 1), (walk[20:22], slice(0, 2))]:
        aligned, transform = align_to(canonical, prev_points, index)
        np.testing.assert_allclose(aligned, second, atol=1e-9)
        np.testing.assert_allclose(transform.apply(canonical), aligned)


def test_normalization_round_trip_and_coverage():
    rng = np.random.default_rng(5)
    data = rng.normal(loc=[0.0, 1.0, 3.0], scale=[0.5, 0.3, 4.0], size=(2000, 28, 3))
    stats = NormalizationStats.fit(data)
    normalized = stats.normalize(data)
    inside = (np.abs(normalized) <= 1.0).reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(inside, 0.95, atol=2e-3)
    np.testing.assert_allclose(stats.denormalize(normalized), data, atol=1e-12)
    as_torch = stats.normalize(torch.as_tensor(data[:3], dtype=torch.float32))
    assert as_torch.dtype == torch.float32
    np.testing.assert_allclose(as_torch.numpy(), normalized[:3], atol=1e-5)
    reloaded = NormalizationStats.from_dict(json.loads(json.dumps(stats.to_dict())))
    np.testing.assert_array_equal(reloaded.normalize(data[:2]), normalized[:2])


@pytest.mark.parametrize("n_frames, fps_in, fps_out, n_out", [(31, 30, 10, 11), (30, 30, 10, 10), (11, 10, 30, 31),
                                                              (1, 30, 10, 1), (100, 60, 20, 34)])
def test_resample_frame_count_rule(n_frames, fps_in, fps_out, n_out):
    assert resample(np.zeros((n_frames, 28, 3)), fps_in, fps_out).shape == (n_out, 28, 3)


def test_resample_constant_velocity_is_exact_and_round_trips():
    start, velocity = np.array([0.2, 0.9, -1.0]), np.array([1.5, 0.0, -0.5])  # per second
    positions = start + np.arange(61)[:, None, None] / 30.0 * velocity + np.zeros((1, 28, 1))
    at_10 = resample(positions, 30, 10)
    np.testing.assert_allclose(at_10, start + np.arange(21)[:, None, None] / 10.0 * velocity + np.zeros((1, 28, 1)),
                               atol=1e-12)
    np.testing.assert_allclose(resample(at_10, 10, 30), positions, atol=1e-12)  # linear data: exact both ways
    wiggly = np.random.default_rng(6).normal(size=(31, 28, 3))
    np.testing.assert_allclose(resample(resample(wiggly, 30, 60), 60, 30), wiggly, atol=1e-12)


def test_resample_quaternions_slerp_midpoints():
    quarter_turn = matrix_to_quaternion(axis_angle_to_matrix(np.array([0.0, np.pi / 2, 0.0])))
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    q = np.stack([identity, quarter_turn])[:, None]  # (2, 1, 4)
    for signed in (q, q * np.array([1.0, -1.0])[:, None, None]):  # -q is the same rotation
        mid = resample_quaternions(signed, 1, 2)
        assert mid.shape == (3, 1, 4)
        eighth_turn = axis_angle_to_matrix(np.array([0.0, np.pi / 4, 0.0]))
        np.testing.assert_allclose(quaternion_to_matrix(mid[1, 0]), eighth_turn, atol=1e-12)
    rng = np.random.default_rng(7)
    track = matrix_to_quaternion(axis_angle_to_matrix(rng.normal(scale=0.2, size=(21, 4, 3)).cumsum(axis=0)))
    back = resample_quaternions(resample_quaternions(track, 30, 60), 60, 30)
    np.testing.assert_allclose(np.abs((back * track).sum(-1)), 1.0, atol=1e-12)
