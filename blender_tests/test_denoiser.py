"""The denoiser, the coordinator, guidance, a tiny overfit and the self-describing checkpoint
(bpy-free, CPU, fast).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest
import torch

from refit_addon.core.diffusion import DDPMScheduler, SchedulerConfig
from refit_addon.core.model import (
    Block,
    BodyPartCoordinator,
    Dense,
    DenoiserConfig,
    GuidedDenoiser,
    MotionDenoiser,
    load_checkpoint,
    pack_for_inference,
    save_checkpoint,
    travel_part,
)
from refit_addon.core.text import TextEncoder

TINY = DenoiserConfig(d_model=64, n_layers=2, n_heads=4, ffn=128, dropout=0.0)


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


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")
def test_packed_inference_gives_the_plain_numbers_and_leaves_autograd_to_addmm():
    model = tiny_denoiser()
    inputs = make_inputs()
    with torch.no_grad():
        plain = model(*inputs)
    assert pack_for_inference(model, rows=34)
    with torch.no_grad():
        packed = model(*inputs)
    torch.testing.assert_close(packed, plain, rtol=1e-4, atol=1e-4)
    layer = Dense(8, 4)   # the packed weight is the one used: a zero one gives the bias alone
    layer.pack(rows=3)
    layer._packed = (torch.ops.mkldnn._reorder_linear_weight(torch.zeros(4, 8), 3), layer.weight._version)
    with torch.no_grad():
        assert torch.equal(layer(torch.ones(3, 8)), layer.bias.expand(3, 4))
    # under autograd the plain path runs, so a gradient reaches the input (the coordinator's use)
    x_t = inputs[0].clone().requires_grad_(True)
    out = model(x_t, *inputs[1:])
    torch.testing.assert_close(out.detach(), plain, rtol=0, atol=0)
    out.sum().backward()
    assert x_t.grad.abs().sum() > 0
    # a weight changed after packing is used as it is now, not as packed
    with torch.no_grad():
        model.out.weight.mul_(2.0)
        changed = model(*inputs)
        model.out._packed = None
        expected = model(*inputs)
    torch.testing.assert_close(changed, expected, rtol=0, atol=0)


def test_the_editor_packs_its_denoiser_where_onednn_is_there():
    from refit_addon.core.engine import Editor

    editor = Editor()
    assert editor.packed == torch.backends.mkldnn.is_available()
    assert editor.packed == (editor.denoiser.out._packed is not None)
    assert editor.coordinator is None or all(m._packed is None for m in editor.coordinator.modules()
                                             if isinstance(m, Dense))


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


def test_guidance_per_keypoint_extrapolates_each_keypoint_by_its_own_w():
    """A style's upper body at w = 3, its legs at 1: each keypoint's pose as at its own w, and
    the common travel at the smallest w (no more than 1), one for the whole frame."""
    model = tiny_denoiser()
    x_t, source, t, progress, text = make_inputs()
    null = torch.zeros(384)
    w = torch.ones(28)
    w[:14] = 3.0
    with torch.no_grad():
        cond = model(x_t, source, t, progress, text)
        uncond = model(x_t, source, t, progress, null.expand(3, -1))
        mixed = GuidedDenoiser(model, source, progress, text, null, w)(x_t, t)
    change = cond - uncond
    per_channel = w.repeat_interleave(3)
    torch.testing.assert_close(mixed, uncond + per_channel * (change - travel_part(change)) + travel_part(change),
                               atol=1e-5, rtol=1e-5)
    by_joint = (mixed - cond).unflatten(-1, (-1, 3))
    torch.testing.assert_close(by_joint[..., 14:, :], torch.zeros_like(by_joint[..., 14:, :]), atol=1e-5, rtol=0)
    assert by_joint[..., :14, :].abs().max() > 1e-4      # w = 1 there is the conditional itself; w = 3 is not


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
