"""The DDPM and DDIM schedulers: one interface, the schedule's math, and the noise they are given.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import pytest
import torch

from refit_addon.core.diffusion import DDIMScheduler, DDPMScheduler, SchedulerConfig
from refit_addon.core.model import (
    pose_noise,
    travel_part,
)

def _scheduler_and_x0(kind, prediction_type, steps):
    """A scheduler set to ``steps``, a seeded generator, and an x0 inside the data range."""
    scheduler = kind(prediction_type=prediction_type)
    scheduler.set_timesteps(steps)
    g = torch.Generator().manual_seed(0)
    x0 = (torch.rand(2, 16, 84, generator=g, dtype=torch.float64) * 2 - 1) * 0.9
    return scheduler, g, x0


def oracle_epsilon(scheduler, x0, sample, t):
    """The noise that, with x0, explains `sample` at step t exactly."""
    alpha_bar = float(scheduler.alphas_cumprod[int(t)])
    return (sample - math.sqrt(alpha_bar) * x0) / math.sqrt(1 - alpha_bar)


# ------------------------------------------------------------------------ schedulers


def test_cosine_schedule_reaches_pure_noise_and_linear_does_not():
    scheduler = DDPMScheduler(num_train_timesteps=100, schedule="cosine")
    assert scheduler.alphas_cumprod[-1] < 1e-3
    assert scheduler.alphas_cumprod[0] > 0.99  # the first step barely noises
    assert torch.all(scheduler.alphas_cumprod[1:] < scheduler.alphas_cumprod[:-1])
    assert scheduler.snr(99) < 1e-3 < 100 < scheduler.snr(0)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(64, 16, 84, generator=g) * 2 - 1
    noise = torch.randn(x0.shape, generator=g)
    x_T = scheduler.add_noise(x0, noise, torch.full((64,), 99))
    assert (x_T - noise).abs().max() < 2e-3  # x_T is the noise, up to sqrt(alpha_bar_T)|x0|
    # the release's linear 1e-4..0.02 over 100 steps keeps 36% of the signal power
    linear = DDPMScheduler(schedule="linear")
    assert 0.3 < float(linear.alphas_cumprod[-1]) < 0.4


def test_add_noise_per_sample_steps_match_scalar_steps():
    scheduler = DDPMScheduler()
    g = torch.Generator().manual_seed(0)
    x0, noise = torch.rand(4, 16, 84, generator=g), torch.randn(4, 16, 84, generator=g)
    t = torch.tensor([0, 10, 50, 99])
    batched = scheduler.add_noise(x0, noise, t)
    for i, ti in enumerate(t.tolist()):
        torch.testing.assert_close(batched[i], scheduler.add_noise(x0[i], noise[i], ti))
    assert not torch.allclose(batched[0], batched[3])


def test_predict_x0_inverts_add_noise_for_epsilon_and_clamps():
    scheduler = DDPMScheduler(prediction_type="epsilon")
    g = torch.Generator().manual_seed(0)
    x0 = (torch.rand(100, 16, 84, generator=g, dtype=torch.float64) * 2 - 1) * 0.9
    noise = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    t = torch.arange(100)
    x_t = scheduler.add_noise(x0, noise, t)
    torch.testing.assert_close(scheduler.predict_x0(noise, t, x_t), x0, atol=1e-6, rtol=0)
    assert torch.equal(scheduler.training_target(x0, noise), noise)
    sample_type = DDPMScheduler(prediction_type="sample")
    assert torch.equal(sample_type.training_target(x0, noise), x0)
    clamped = sample_type.predict_x0(torch.tensor([-3.0, 0.5, 2.0]), 10, torch.zeros(3))
    assert clamped.tolist() == [-1.0, 0.5, 1.0]


@pytest.mark.parametrize("prediction_type", ["sample", "epsilon"])
@pytest.mark.parametrize("steps", [100, 20])
def test_ddpm_with_the_true_prediction_recovers_x0(prediction_type, steps):
    scheduler, g, x0 = _scheduler_and_x0(DDPMScheduler, prediction_type, steps)
    x = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    for t in scheduler.timesteps:
        out = x0 if prediction_type == "sample" else oracle_epsilon(scheduler, x0, x, t)
        x = scheduler.step(out, t, x, noise=torch.randn(x.shape, generator=g, dtype=x.dtype))
    torch.testing.assert_close(x, x0, atol=1e-6, rtol=0)


def test_ddpm_steps_keep_the_forward_marginals():
    """With the true x0, x_t after reverse steps is distributed as q(x_t | x0) (eq. 4):
    a wrong posterior variance or mean coefficient shows up here."""
    scheduler = DDPMScheduler()
    g = torch.Generator().manual_seed(0)
    n = 40_000
    x0 = torch.full((n, 1), 0.6, dtype=torch.float64)
    x = scheduler.add_noise(x0, torch.randn(x0.shape, generator=g, dtype=torch.float64), 99)
    for t in range(99, 3, -1):  # lands on x_3, where sigma^2 = beta_t would be 15% too wide
        x = scheduler.step(x0, t, x, noise=torch.randn(x.shape, generator=g, dtype=x.dtype))
    alpha_bar = float(scheduler.alphas_cumprod[3])
    std = math.sqrt(1 - alpha_bar)
    assert abs(x.mean().item() - math.sqrt(alpha_bar) * 0.6) < 4 * std / math.sqrt(n)
    assert abs(x.std().item() / std - 1) < 0.02  # sampling error ~0.4%


def test_ddpm_adds_the_noise_it_is_given():
    scheduler = DDPMScheduler()
    scheduler.set_timesteps(100)
    g = torch.Generator().manual_seed(0)
    x0, x, noise = (torch.randn(2, 16, 84, generator=g, dtype=torch.float64) for _ in range(3))
    given = scheduler.step(x0, 50, x, noise=noise)
    mean = scheduler.step(x0, 50, x, noise=torch.zeros_like(noise))
    torch.testing.assert_close(given - mean, math.sqrt(scheduler.variance(50)) * noise)
    with pytest.raises(ValueError, match="needs the noise"):
        scheduler.step(x0, 50, x)
    torch.testing.assert_close(scheduler.step(x0, 0, x), scheduler.step(x0, 0, x, noise=noise))   # the last step adds none


@pytest.mark.parametrize("kind", ["ddpm", "ddim"])
def test_both_schedulers_say_what_a_step_needs(kind):
    """One interface: step(model_output, t, sample, noise); ``stochastic`` says whether to
    draw noise, ``variance(t)`` what a step adds (DDIM at eta = 0: nothing, noise ignored)."""
    scheduler = (DDPMScheduler if kind == "ddpm" else DDIMScheduler)()
    scheduler.set_timesteps(10)
    g = torch.Generator().manual_seed(0)
    x0, x, noise = (torch.randn(2, 16, 84, generator=g, dtype=torch.float64) for _ in range(3))
    adds = [scheduler.variance(int(t)) for t in scheduler.timesteps]
    assert scheduler.stochastic == (kind == "ddpm") == all(v > 0 for v in adds[:-1])
    moved = scheduler.step(x0, 49, x, noise=noise) - scheduler.step(x0, 49, x, noise=torch.zeros_like(noise))
    torch.testing.assert_close(moved, math.sqrt(scheduler.variance(49)) * noise)


def test_travel_part_is_the_frames_common_horizontal_shift():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 16, 84, generator=g)
    travel = travel_part(x).unflatten(-1, (-1, 3))
    joints = x.unflatten(-1, (-1, 3))
    torch.testing.assert_close(travel[..., [0, 2]], joints[..., [0, 2]].mean(-2, keepdim=True).expand(-1, -1, 28, -1))
    assert (travel[..., 1] == 0).all()                              # height is pose, not travel
    rest = (x - travel_part(x)).unflatten(-1, (-1, 3))[..., [0, 2]].mean(-2)
    torch.testing.assert_close(rest, torch.zeros_like(rest))        # nothing of it left
    torch.testing.assert_close(travel_part(travel_part(x)), travel_part(x))


def test_pose_noise_is_the_generators_draw_without_its_travel():
    noise = pose_noise((3, 16, 84), torch.Generator().manual_seed(4))
    drawn = torch.randn(3, 16, 84, generator=torch.Generator().manual_seed(4))
    torch.testing.assert_close(noise, drawn - travel_part(drawn))
    torch.testing.assert_close(travel_part(noise), torch.zeros_like(noise))     # no drift drawn
    heights = noise.unflatten(-1, (-1, 3))[..., 1]
    torch.testing.assert_close(heights, drawn.unflatten(-1, (-1, 3))[..., 1])   # the pose's noise stays


@pytest.mark.parametrize("prediction_type", ["sample", "epsilon"])
@pytest.mark.parametrize("steps", [10, 20])
def test_ddim_with_the_exact_x0_returns_x0_along_one_noise(prediction_type, steps):
    scheduler, g, x0 = _scheduler_and_x0(DDIMScheduler, prediction_type, steps)
    noise = torch.randn(x0.shape, generator=g, dtype=torch.float64)
    x = scheduler.add_noise(x0, noise, int(scheduler.timesteps[0]))
    timesteps = scheduler.timesteps.tolist()
    for i, t in enumerate(timesteps):
        out = x0 if prediction_type == "sample" else oracle_epsilon(scheduler, x0, x, t)
        x = scheduler.step(out, t, x)
        if i + 1 < len(timesteps):  # eta = 0: every x_t lies on x0's path through that noise
            expected = scheduler.add_noise(x0, noise, timesteps[i + 1])
            torch.testing.assert_close(x, expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(x, x0, atol=1e-9, rtol=0)


def test_set_timesteps_trailing_spacing():
    scheduler = DDIMScheduler()
    for n in (1, 10, 15, 20, 100):
        scheduler.set_timesteps(n)
        ts = scheduler.timesteps
        assert len(ts) == n and ts[0] == 99 and ts[-1] >= 0
        assert torch.all(ts[1:] < ts[:-1])
    assert scheduler.timesteps.tolist() == list(range(99, -1, -1))
    scheduler.set_timesteps(10)
    assert scheduler.timesteps.tolist() == [99, 89, 79, 69, 59, 49, 39, 29, 19, 9]
    with pytest.raises(ValueError):
        scheduler.step(torch.zeros(3), 50, torch.zeros(3))  # 50 is not one of the 10
    with pytest.raises(ValueError):
        scheduler.set_timesteps(101)


def test_scheduler_config_is_recorded():
    scheduler = DDIMScheduler(schedule="linear", prediction_type="epsilon")
    assert asdict(scheduler.config) == {
        "num_train_timesteps": 100,
        "schedule": "linear",
        "prediction_type": "epsilon",
        "clip_sample": 1.0,
    }
    assert SchedulerConfig().prediction_type == "sample"
    with pytest.raises(ValueError):
        DDPMScheduler(prediction_type="v_prediction")
