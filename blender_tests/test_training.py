"""The training loop: resumable state, export the engine loads, DDP on two gloo processes."""

from __future__ import annotations

import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from refit_addon.core.engine import Editor
from refit_addon.core.model import DenoiserConfig
from refit_addon.core.procedural import walk_keypoints
from refit_addon.training.sampler import CONTEXT, WindowSampler
from refit_addon.training.trainer import TrainConfig, Trainer
from helpers import TINY_CONFIG
from test_training_data import synthetic_cache  # noqa: F401  (a pytest fixture)

TINY = DenoiserConfig(**TINY_CONFIG)


def _trainer(cache, state_dir, seed=0, **kw):
    config = TrainConfig(denoiser=TINY, coordinator_layers=1, batch_size=16, warmup_steps=2, seed=seed)
    sampler = WindowSampler(cache, "train", seed=seed)
    text = torch.randn(len(cache.instructions), 384, generator=torch.Generator().manual_seed(1))
    return Trainer(config, sampler, text, state_dir, stats=cache.stats, context=CONTEXT, log=lambda *a, **k: None, **kw)


def _weights(module):
    return torch.cat([p.detach().flatten() for p in module.parameters()])


def test_state_resumes_exactly(synthetic_cache, tmp_path):  # noqa: F811
    a = _trainer(synthetic_cache, tmp_path / "a")
    for _ in range(3):
        a.train_step(a.sampler.sample(16))
    a.save_state()
    b = _trainer(synthetic_cache, tmp_path / "a", seed=5)   # different seed: everything must come from the state
    assert b.load_state() and b.step == 3
    torch.testing.assert_close(_weights(b.denoiser), _weights(a.denoiser))
    torch.testing.assert_close(_weights(b.ema), _weights(a.ema))
    torch.set_rng_state(torch.load(tmp_path / "a" / "train_state.pt", weights_only=False)["torch_rng"])
    la = a.train_step(a.sampler.sample(16))
    b.load_state()
    lb = b.train_step(b.sampler.sample(16))
    assert la["loss"] == pytest.approx(lb["loss"], rel=1e-5)
    torch.testing.assert_close(_weights(b.denoiser), _weights(a.denoiser))


def test_loss_falls_and_export_loads_in_the_engine(synthetic_cache, tmp_path):  # noqa: F811
    t = _trainer(synthetic_cache, tmp_path / "s")
    t.config.lr = 3e-3
    t.config.high_noise_share, t.config.relative_floor = 0.0, None   # the plain loss, comparable step to step
    losses = [t.train_step(t.sampler.sample(16))["mse"] for _ in range(60)]
    # the residual is learned at unit scale (measure_residual_scale): predicting 0 scores ~1
    assert np.mean(losses[-10:]) < 0.7 * np.mean(losses[:5])
    path = tmp_path / "editor.safetensors"
    t.export(path, window=16)
    editor = Editor(path)
    assert editor.metadata["train_steps"] == 60 and editor.context == CONTEXT
    walk = walk_keypoints(45).astype(np.float32)
    out = editor.edit(walk, 30.0, [(10, 40, "raise the right hand")], sampler="ddim")
    np.testing.assert_array_equal(out[:10], walk[:10])


def test_resume_refuses_another_model(synthetic_cache, tmp_path):  # noqa: F811
    a = _trainer(synthetic_cache, tmp_path)
    a.save_state()
    config = TrainConfig(denoiser=DenoiserConfig(d_model=48, n_layers=1, n_heads=2, ffn=64))
    b = Trainer(config, a.sampler, a.text, tmp_path, stats=a.stats, log=lambda *a, **k: None)
    with pytest.raises(ValueError, match="different model config"):
        b.load_state()


def _ddp_worker(rank, world, port, cache, out):
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    t = _trainer(cache, out, seed=rank)    # each rank its own batches, as scripts/train.py seeds them
    assert t.world == world
    for _ in range(2):
        t.train_step(t.sampler.sample(8))
    torch.save(_weights(t.denoiser), out / f"rank{rank}.pt")
    t.save_state()                          # rank 0 writes it
    torch.distributed.barrier()
    assert t.load_state() and t.step == 2   # each rank resumes, with its own batches
    torch.save({"scale": t.residual_scale, "batch": t.sampler.sample(8)["target"]}, out / f"resumed{rank}.pt")
    torch.distributed.destroy_process_group()


def test_ddp_on_two_gloo_processes_keeps_replicas_equal(synthetic_cache, tmp_path):  # noqa: F811
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_ddp_worker, args=(2, port, synthetic_cache, tmp_path), nprocs=2, join=True)
    w0, w1 = torch.load(tmp_path / "rank0.pt"), torch.load(tmp_path / "rank1.pt")
    torch.testing.assert_close(w0, w1)          # gradients were averaged across ranks
    single = _trainer(synthetic_cache, tmp_path / "single")
    assert not torch.allclose(w0, _weights(single.denoiser))  # and training moved them
    r0, r1 = torch.load(tmp_path / "resumed0.pt"), torch.load(tmp_path / "resumed1.pt")
    torch.testing.assert_close(r0["scale"], r1["scale"])      # one residual scale for all ranks
    assert not torch.allclose(r0["batch"], r1["batch"])       # resumed ranks draw different windows


def test_residual_scale_is_measured_without_moving_the_batches(synthetic_cache, tmp_path):  # noqa: F811
    t = _trainer(synthetic_cache, tmp_path / "r")
    untouched = WindowSampler(synthetic_cache, "train", seed=0)
    scale = t.residual_scale
    assert scale.shape == (3,) and bool((scale > 1e-3).all())
    a, b = t.sampler.sample(16), untouched.sample(16)
    torch.testing.assert_close(a["target"], b["target"])
    r = (a["target"] - a["source"])[:, CONTEXT:].reshape(-1, 3)
    assert 0.2 < float(r.square().mean().sqrt() / scale.square().mean().sqrt()) < 5.0
    path = tmp_path / "editor.safetensors"
    t.export(path, window=16)
    torch.testing.assert_close(Editor(path).residual_scale, scale.repeat(28))


def test_high_noise_share_and_relative_loss(synthetic_cache, tmp_path):  # noqa: F811
    t = _trainer(synthetic_cache, tmp_path / "h")
    t.config.high_noise_share, t.config.relative_floor = 0.0, None
    assert int(t.sample_steps(2000).min()) == 0
    t.config.high_noise_share = 1.0
    assert int(t.sample_steps(500).min()) >= 70
    t.config.high_noise_share = 0.5
    share = float((t.sample_steps(4000) >= 70).float().mean())
    assert share == pytest.approx(0.5 + 0.5 * 0.3, abs=0.04)
    batch = t.sampler.sample(16)
    plain = t.train_step(batch)
    t.config.relative_floor = 0.1     # small edits weigh as much as large ones: the loss grows
    relative = t.train_step(batch)
    assert relative["loss"] > 1.2 * relative["mse"] and plain["loss"] == plain["mse"]


def test_velocity_weight_adds_the_error_of_the_steps(synthetic_cache, tmp_path):  # noqa: F811
    """--velocity-weight: the loss gains the error of the change's frame-to-frame steps; 0 adds nothing."""
    batch = None
    losses = {}
    for weight in (0.0, 5.0):
        t = _trainer(synthetic_cache, tmp_path / str(weight))       # same seed: the same draws and weights
        t.config.relative_floor, t.config.velocity_weight = None, weight
        t.residual_scale = torch.ones(3)                             # not measured on the sampler's draws
        batch = batch or t.sampler.sample(16)
        torch.manual_seed(0)                                         # the same dropout masks
        losses[weight] = t.train_step(batch)
    assert losses[0.0]["loss"] == losses[0.0]["mse"] and losses[5.0]["mse"] == pytest.approx(losses[0.0]["mse"])
    assert losses[5.0]["loss"] > 1.5 * losses[5.0]["mse"]


def test_a_run_can_start_from_exported_weights(synthetic_cache, tmp_path):  # noqa: F811
    a = _trainer(synthetic_cache, tmp_path / "a")
    for _ in range(3):
        a.train_step(a.sampler.sample(16))
    path = tmp_path / "editor.safetensors"
    a.export(path, window=16)
    b = _trainer(synthetic_cache, tmp_path / "b", seed=4)
    b.init_from(path)
    assert b.step == 3
    torch.testing.assert_close(_weights(b.denoiser), _weights(a.ema), atol=2e-3, rtol=1e-3)   # fp16 file
    torch.testing.assert_close(_weights(b.coordinator), _weights(a.coordinator), atol=2e-3, rtol=1e-3)
    torch.testing.assert_close(b.residual_scale, a.residual_scale)
    b.train_step(b.sampler.sample(16))
    assert b.step == 4


def test_train_script_reads_weight_pairs_and_refuses_others_in_words():
    import importlib.util

    from helpers import ROOT

    spec = importlib.util.spec_from_file_location("train_script", ROOT / "scripts" / "train.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script._pairs("--task-weights", ["style=0.7", "fine=0.25"]) == {"style": 0.7, "fine": 0.25}
    assert script._pairs("--task-weights", []) is None
    with pytest.raises(SystemExit, match="--task-weights takes NAME=WEIGHT pairs, got style"):
        script._pairs("--task-weights", ["style"])


def test_the_wide_size_is_the_one_the_model_card_measures():
    """scripts/train.py --size wide: twice the shipped width, 3.59M parameters (model card,
    "The instruction space")."""
    import importlib.util

    from helpers import ROOT

    from refit_addon.core.model import DenoiserConfig, MotionDenoiser

    spec = importlib.util.spec_from_file_location("train_script", ROOT / "scripts" / "train.py")
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    wide = script.MODEL_SIZES["wide"]
    assert wide == DenoiserConfig.wide() and wide.d_model == 2 * DenoiserConfig.cpu().d_model
    params = sum(p.numel() for p in MotionDenoiser(wide).parameters())
    assert round(params / 1e6, 2) == 3.59


def test_widening_keeps_what_the_network_computes_and_noise_breaks_the_copies_apart():
    """training/widen.py: twice the width and heads, the same prediction (Net2WiderNet), the
    shipped size widened to the one --size wide trains; with noise the copies differ a little."""
    from refit_addon.core.model import BodyPartCoordinator, MotionDenoiser
    from refit_addon.training.widen import wider_config, widen_coordinator, widen_denoiser

    torch.manual_seed(0)
    config = DenoiserConfig(d_model=32, n_layers=2, n_heads=2, ffn=64, dropout=0.0)
    small, coordinator = MotionDenoiser(config).eval(), BodyPartCoordinator(config).eval()
    with torch.no_grad():            # a trained network's text statistics, not the identity
        small.set_text_statistics(torch.randn(50, config.text_dim))
    x, source, text = torch.randn(3, 16, 84), torch.randn(3, 16, 84), torch.randn(3, 384)
    text[0] = 0.0                    # the null text too
    t, progress = torch.tensor([0, 42, 99]), torch.tensor([0.0, 0.3, 0.89])
    big, big_coordinator = widen_denoiser(small).eval(), widen_coordinator(coordinator).eval()
    assert big.config == wider_config(config) and big.config.d_model == 64 and big.config.n_heads == 4
    with torch.no_grad():
        torch.testing.assert_close(big(x, source, t, progress, text), small(x, source, t, progress, text),
                                   atol=1e-5, rtol=1e-4)
        torch.testing.assert_close(big_coordinator(x, t), coordinator(x, t), atol=1e-5, rtol=1e-4)
        noised = widen_denoiser(small, noise=0.01).eval()
        gap = (noised(x, source, t, progress, text) - small(x, source, t, progress, text)).abs()
    assert 0 < float(gap.mean()) < 0.05
    w = noised.backbone.blocks[0].ffn_in.weight
    assert not torch.equal(w[:, :64], w[:, 64:])     # a unit and its copy are no longer one
    assert wider_config(DenoiserConfig.cpu()) == DenoiserConfig.wide()
