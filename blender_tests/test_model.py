"""Tests for the bpy-free learning core: denoiser, coordinator, schedulers, checkpoints, text.

CPU only and fast (the whole file runs in well under a minute on 2 cores); the text
encoder is loaded once per module.
"""

from __future__ import annotations

import ast
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from refit_addon.core.diffusion import DDIMScheduler, DDPMScheduler, SchedulerConfig
from refit_addon.core.model import (
    Block,
    BodyPartCoordinator,
    Dense,
    DenoiserConfig,
    GuidedDenoiser,
    MotionDenoiser,
    load_checkpoint,
    pose_noise,
    save_checkpoint,
    travel_part,
)
from refit_addon.core.text import TextEncoder

CORE = Path(__file__).resolve().parents[1] / "refit_addon" / "core"
TINY = DenoiserConfig(d_model=64, n_layers=2, n_heads=4, ffn=128, dropout=0.0)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """These tensors are tiny: one thread is faster, and with a second process on the 2
    cores, two spinning OpenMP threads made the overfit test 10x slower (48 s vs 4.5 s)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def make_inputs(B=3, W=16, seed=0, config=TINY):
    g = torch.Generator().manual_seed(seed)
    x_t = torch.randn(B, W, config.n_features, generator=g)
    source = torch.rand(B, W, config.n_features, generator=g) * 2 - 1
    t = torch.randint(0, 100, (B,), generator=g)
    progress = torch.rand(B, generator=g) * 0.9
    text = torch.nn.functional.normalize(torch.randn(B, config.text_dim, generator=g), dim=-1)
    return x_t, source, t, progress, text


def tiny_denoiser(seed=0, config=TINY):
    torch.manual_seed(seed)
    return MotionDenoiser(config).eval()


def oracle_epsilon(scheduler, x0, sample, t):
    """The noise that, with x0, explains `sample` at step t exactly."""
    alpha_bar = float(scheduler.alphas_cumprod[int(t)])
    return (sample - math.sqrt(alpha_bar) * x0) / math.sqrt(1 - alpha_bar)


# ----------------------------------------------------------------------------- model


@pytest.mark.parametrize("W", [16, 8, 2])
def test_denoiser_output_shape(W):
    out = tiny_denoiser()(*make_inputs(B=3, W=W))
    assert out.shape == (3, W, 84)
    assert torch.isfinite(out).all()


def test_denoiser_rejects_window_longer_than_max_frames():
    with pytest.raises(ValueError, match="at most 16"):
        tiny_denoiser()(*make_inputs(W=17))


def test_every_condition_reaches_the_output():
    model = tiny_denoiser()
    inputs = make_inputs()
    base = model(*inputs)
    for i, name in enumerate(["x_t", "source", "t", "progress", "text_emb"]):
        changed = list(inputs)
        changed[i] = (inputs[i] + 7) % 100 if name == "t" else inputs[i] + 0.3
        diff = (model(*changed) - base).abs().max()
        assert diff > 1e-4, f"changing {name} does not change the output"


def test_block_is_the_pytorch_pre_norm_encoder_layer():
    """Block and Dense are nn.TransformerEncoderLayer(norm_first, gelu) and nn.Linear written
    out (weights transposed): the same function in eval; dropout acts in training."""
    torch.manual_seed(0)
    block = Block(64, 4, 128, dropout=0.1)
    layer = torch.nn.TransformerEncoderLayer(64, 4, 128, 0.1, activation="gelu", batch_first=True, norm_first=True)
    with torch.no_grad():
        for mine, theirs in ((block.qkv, (layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias)),
                             (block.proj, (layer.self_attn.out_proj.weight, layer.self_attn.out_proj.bias)),
                             (block.ffn_in, (layer.linear1.weight, layer.linear1.bias)),
                             (block.ffn_out, (layer.linear2.weight, layer.linear2.bias))):
            mine.weight.copy_(theirs[0].t())
            mine.bias.copy_(theirs[1])
        block.norm1.load_state_dict(layer.norm1.state_dict())
        block.norm2.load_state_dict(layer.norm2.state_dict())
    x = torch.randn(3, 17, 64)
    block.eval(), layer.eval()
    with torch.inference_mode():
        torch.testing.assert_close(block(x), layer(x), atol=1e-5, rtol=1e-5)
    dense, linear = Dense(64, 9), torch.nn.Linear(64, 9)
    with torch.no_grad():
        linear.weight.copy_(dense.weight.t())
        linear.bias.copy_(dense.bias)
    torch.testing.assert_close(dense(x), linear(x))
    block.train()
    assert not torch.equal(block(x), block(x))   # dropout is on in training


def test_coordinator_gives_one_logit_per_window_and_a_gradient():
    torch.manual_seed(0)
    coordinator = BodyPartCoordinator(TINY).eval()
    x, _, t, _, _ = make_inputs(B=5, W=16)
    x.requires_grad_(True)
    logits = coordinator(x, t)
    assert logits.shape == (5,)
    logits.sum().backward()  # the guidance pushes the sample along this gradient
    assert x.grad.shape == x.shape and x.grad.abs().sum() > 0


def test_same_seed_same_weights_and_outputs():
    a, b, c = tiny_denoiser(seed=1), tiny_denoiser(seed=1), tiny_denoiser(seed=2)
    inputs = make_inputs()
    assert torch.equal(a(*inputs), b(*inputs))
    assert torch.equal(a(*inputs), a(*inputs))
    assert not torch.allclose(a(*inputs), c(*inputs))
    # dropout draws from the global generator: reseeding reproduces a training forward
    config = DenoiserConfig(d_model=64, n_layers=2, n_heads=4, ffn=128, dropout=0.1)
    model = tiny_denoiser(config=config).train()
    torch.manual_seed(5)
    first = model(*inputs)
    torch.manual_seed(5)
    assert torch.equal(first, model(*inputs))
    assert not torch.equal(first, model(*inputs))  # not reseeded: other dropout masks


def test_sampling_is_reproducible_with_a_generator():
    model = tiny_denoiser()
    scheduler = DDPMScheduler()
    scheduler.set_timesteps(10)
    _, source, _, progress, text = make_inputs(B=2)
    null = torch.zeros(384)

    def sample(seed):
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(source.shape, generator=g)
        with torch.no_grad():
            denoiser = GuidedDenoiser(model, source, progress, text, null, 3.0)
            for t in scheduler.timesteps:
                out = denoiser(x, t)
                x = scheduler.step(out, t, x, noise=torch.randn(x.shape, generator=g))
        return x

    assert torch.equal(sample(0), sample(0))
    assert not torch.allclose(sample(0), sample(1))


# -------------------------------------------------------------------------- guidance


def test_guidance_weights_select_and_extrapolate_branches():
    model = tiny_denoiser()
    x_t, source, t, progress, text = make_inputs()
    null = torch.zeros(384)
    with torch.no_grad():
        cond = model(x_t, source, t, progress, text)
        uncond = model(x_t, source, t, progress, null.expand(3, -1))
        w0, w1, w3 = (GuidedDenoiser(model, source, progress, text, null, w)(x_t, t) for w in (0.0, 1.0, 3.0))
    assert not torch.allclose(cond, uncond, atol=1e-4)  # the text matters, so the checks bite
    torch.testing.assert_close(w0, uncond, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(w1, cond, atol=1e-5, rtol=1e-5)
    # w = 3 extrapolates the pose; the frame's common horizontal travel stays conditional
    change = cond - uncond
    torch.testing.assert_close(w3, uncond + 3 * change - 2 * travel_part(change), atol=1e-5, rtol=1e-5)
    moved = (w3 - cond).unflatten(-1, (-1, 3))[..., [0, 2]].mean(-2)   # no common horizontal shift
    torch.testing.assert_close(moved, torch.zeros_like(moved), atol=1e-5, rtol=1e-5)
    assert (w3 - (uncond + 3 * (cond - uncond))).abs().max() > 1e-4     # ...unlike plain CFG


def test_guidance_runs_one_forward_of_twice_the_batch_per_step():
    model = tiny_denoiser()
    batches, conditioned = [], []
    model.backbone.register_forward_hook(lambda module, args, out: batches.append(out.shape[0]))
    model.source_in.register_forward_hook(lambda module, args, out: conditioned.append(out.shape[0]))
    x_t, source, t, progress, text = make_inputs(B=3)
    with torch.no_grad():
        denoiser = GuidedDenoiser(model, source, 0.25, text, torch.zeros(384), 3.0)
        first, again = denoiser(x_t, 50), denoiser(x_t, 50)
        plain = model(x_t, source, torch.full((3,), 50), torch.full((3,), 0.25), text)
    assert batches == [6, 6, 3] and conditioned == [6, 3]   # the window's condition: computed once
    torch.testing.assert_close(first, again)
    batches.clear()
    torch.testing.assert_close(GuidedDenoiser(model, source, 0.25, text, torch.zeros(384), 1.0)(x_t, 50), plain)
    assert batches == [3]   # w = 1 is the conditional branch: the unconditional one is not run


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
    scheduler = DDPMScheduler(prediction_type=prediction_type)
    scheduler.set_timesteps(steps)
    g = torch.Generator().manual_seed(0)
    x0 = (torch.rand(2, 16, 84, generator=g, dtype=torch.float64) * 2 - 1) * 0.9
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
    scheduler = DDIMScheduler(prediction_type=prediction_type)
    scheduler.set_timesteps(steps)
    g = torch.Generator().manual_seed(0)
    x0 = (torch.rand(2, 16, 84, generator=g, dtype=torch.float64) * 2 - 1) * 0.9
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


# -------------------------------------------------------------------------- training


def test_tiny_denoiser_overfits_one_triplet():
    """A fixed (source, target, text): the x0 loss must fall at least 10x in 200 steps."""
    torch.manual_seed(0)
    model = MotionDenoiser(TINY)
    scheduler = DDPMScheduler()
    g = torch.Generator().manual_seed(1)
    source = torch.rand(1, 16, 84, generator=g) * 1.6 - 0.8
    target = (source + 0.3 * torch.sin(torch.linspace(0, 6, 16))[None, :, None]).clamp(-1, 1)
    text = torch.nn.functional.normalize(torch.randn(1, 384, generator=g), dim=-1)
    B = 32
    progress = torch.full((B,), 0.3)

    def loss_on(t, noise):
        x0 = target.expand(B, -1, -1)
        x_t = scheduler.add_noise(x0, noise, t)
        pred = model(x_t, source.expand(B, -1, -1), t, progress, text.expand(B, -1))
        return torch.nn.functional.mse_loss(pred, scheduler.training_target(x0, noise))

    eval_t = torch.linspace(0, 99, B).long()  # every noise level, fixed noise
    eval_noise = torch.randn(B, 16, 84, generator=g)

    def eval_loss():
        with torch.no_grad():
            return loss_on(eval_t, eval_noise).item()

    before = eval_loss()
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3, weight_decay=0.0)
    for _ in range(200):
        t = torch.randint(0, 100, (B,), generator=g)
        loss = loss_on(t, torch.randn(B, 16, 84, generator=g))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
    after = eval_loss()
    assert after * 10 <= before, f"loss {before:.4f} -> {after:.4f}"


# ------------------------------------------------------------------------ checkpoint


@pytest.mark.parametrize("fp16", [False, True])
def test_checkpoint_round_trip_describes_itself(tmp_path, fp16):
    denoiser = tiny_denoiser(seed=3)
    torch.manual_seed(4)
    coordinator = BodyPartCoordinator(TINY).eval()
    norm = {"min": np.array([-1.2, 0.0, -0.8]), "max": np.array([1.1, 1.9, 0.9])}
    config = {"denoiser": asdict(TINY), "scheduler": asdict(SchedulerConfig())}
    path = tmp_path / "refit.safetensors"
    save_checkpoint(
        path,
        {"denoiser": denoiser, "coordinator": coordinator},
        config,
        {"normalization": norm, "text_encoder": TextEncoder.ENCODER_ID, "step": np.int64(1200)},
        fp16=fp16,
    )
    state_dicts, metadata = load_checkpoint(path)

    assert metadata["config"] == config
    assert metadata["text_encoder"] == "all-MiniLM-L6-v2"
    assert metadata["normalization"] == {"min": [-1.2, 0.0, -0.8], "max": [1.1, 1.9, 0.9]}
    assert metadata["step"] == 1200
    assert metadata["dtype"] == ("float16" if fp16 else "float32")
    assert set(state_dicts) == {"denoiser", "coordinator"}

    # rebuilt from the file alone
    rebuilt = MotionDenoiser(DenoiserConfig(**metadata["config"]["denoiser"])).eval()
    rebuilt.load_state_dict(state_dicts["denoiser"])
    rebuilt_coordinator = BodyPartCoordinator(DenoiserConfig(**metadata["config"]["denoiser"]))
    rebuilt_coordinator.eval().load_state_dict(state_dicts["coordinator"])
    inputs = make_inputs()
    with torch.no_grad():
        expected, got = denoiser(*inputs), rebuilt(*inputs)
        expected_logit = coordinator(inputs[0], inputs[2])
        got_logit = rebuilt_coordinator(inputs[0], inputs[2])
    if fp16:
        assert all(v.dtype == torch.float32 for v in state_dicts["denoiser"].values())
        torch.testing.assert_close(got, expected, atol=2e-2, rtol=2e-2)
        torch.testing.assert_close(got_logit, expected_logit, atol=2e-2, rtol=2e-2)
        assert not torch.equal(got, expected)  # the weights really were rounded
    else:
        assert torch.equal(got, expected)
        assert torch.equal(got_logit, expected_logit)


def test_fp16_checkpoint_is_half_the_size(tmp_path):
    model = tiny_denoiser()
    save_checkpoint(tmp_path / "a.safetensors", {"denoiser": model}, {}, fp16=False)
    save_checkpoint(tmp_path / "b.safetensors", {"denoiser": model}, {}, fp16=True)
    full, half = (tmp_path / "a.safetensors").stat().st_size, (tmp_path / "b.safetensors").stat().st_size
    assert 0.45 < half / full < 0.55


def test_load_refuses_a_foreign_safetensors_file(tmp_path):
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, tmp_path / "other.safetensors")
    with pytest.raises(ValueError, match="not a ReFit checkpoint"):
        load_checkpoint(tmp_path / "other.safetensors")
    with pytest.raises(ValueError):
        save_checkpoint(tmp_path / "x.safetensors", {"a.b": tiny_denoiser()}, {})


# ------------------------------------------------------------------------------ text


@pytest.fixture(scope="module")
def encoder():
    enc = TextEncoder()
    enc.load()
    return enc


def test_text_vectors_are_unit_float32_and_cached(encoder):
    texts = ["raise the right hand", "raise the right hand", "walk like an old man"]
    vectors = encoder.encode(texts)
    assert vectors.shape == (3, 384) and vectors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0, atol=1e-5)
    assert np.array_equal(vectors[0], vectors[1])  # identical strings, identical vectors
    assert not np.allclose(vectors[0], vectors[2], atol=1e-3)
    assert np.array_equal(encoder.encode(["raise the right hand"])[0], vectors[0])
    vectors[0] = 0  # the caller's array is its own: the cache is untouched
    assert np.linalg.norm(encoder.encode(["raise the right hand"])[0]) > 0.99


def test_text_vectors_are_sentence_transformers_own(encoder):
    """The plain-torch MiniLM (core/minilm.py) against the library it stands in for, on a
    batch of mixed lengths (padding), capitals and accents, and a text past the token limit."""
    import os

    os.environ["HF_HUB_OFFLINE"] = "1"
    from sentence_transformers import SentenceTransformer

    from refit_addon.core.text import _bundled_model_path

    texts = ["raise the right hand higher", "Walk like an OLD man, slowly", "x",
             "tourne la tête à gauche — très vite!", "kick " * 300]
    reference = SentenceTransformer(str(_bundled_model_path()), device="cpu", local_files_only=True)
    expected = reference.encode(texts, normalize_embeddings=True, convert_to_numpy=True)
    np.testing.assert_allclose(encoder.encode(texts), expected, atol=2e-6)


def test_text_is_the_same_from_a_fresh_encoder(encoder):
    fresh = TextEncoder()
    text = ["kick with the left leg", "wave with both arms"]
    np.testing.assert_allclose(fresh.encode(text), encoder.encode(text), atol=1e-6)


def test_empty_text_is_zero_and_never_encoded():
    fresh = TextEncoder()
    vectors = fresh.encode(["", ""])
    assert vectors.shape == (2, 384) and not vectors.any()
    assert not fresh.loaded  # the null text never needs the model
    assert not fresh.null().any() and fresh.null().shape == (384,)


def test_text_similarity_follows_meaning(encoder):
    raise_hand, lift_arm, old_man = encoder.encode(
        ["raise the right hand", "lift the right arm", "walk like an old man"]
    )
    assert raise_hand @ lift_arm > raise_hand @ old_man + 0.1


def test_text_disk_cache_survives_a_new_encoder(tmp_path, encoder):
    path = tmp_path / "cache" / "text.npz"
    first = TextEncoder(cache_path=path)
    first._model = encoder.load()  # share the loaded model: this test is about the cache
    vectors = first.encode(["turn left", "", "jump higher"])
    assert path.exists()
    second = TextEncoder(cache_path=path)
    assert len(second) == 2  # "" is not stored
    assert np.array_equal(second.encode(["jump higher", "turn left", ""]), vectors[[2, 0, 1]])
    assert not second.loaded  # everything came from the file


# ---------------------------------------------------------------------------- layering


@pytest.mark.parametrize("module", ["text.py", "minilm.py", "parts.py", "diffusion.py", "model.py"])
def test_core_modules_never_import_blender(module):
    tree = ast.parse((CORE / module).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module.split(".")[0])
    assert "torch" in imported or "numpy" in imported  # the walk did find the imports
    assert not imported & {"bpy", "mathutils", "bmesh"}


def test_text_is_standardized_and_the_null_text_stays_null():
    model = MotionDenoiser(TINY)
    bank = torch.nn.functional.normalize(torch.randn(50, 384) * 0.1 + torch.randn(384), dim=-1)
    model.set_text_statistics(bank)
    z = model.standardize_text(bank)
    assert float(z.mean(0).abs().max()) < 1e-4 and float(z.std(0).max()) <= 1.0 + 1e-4
    assert float(z.std(0).median()) == pytest.approx(1.0, abs=1e-3)
    assert torch.equal(model.standardize_text(torch.zeros(3, 384)), torch.zeros(3, 384))
    restored = MotionDenoiser(TINY)
    restored.load_state_dict(model.state_dict())     # the statistics travel with the weights
    torch.testing.assert_close(restored.standardize_text(bank), z)
