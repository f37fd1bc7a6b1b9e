"""Measure denoiser sizes on this machine: training and sampling throughput.

Training: forward + backward (and + AdamW step) of a batch of windows, in train mode
(dropout on), for the CPU default, a narrower-deeper and a wider-shallower variant of
about the same parameter count, and optionally the paper's size. Sampling: one guided
window (classifier-free guidance: batch 2 in one forward), per model call and per full
sampler run (DDIM 10/20 steps, DDPM 100), plus the coordinator's gradient (batch 1).

    python scripts/bench_denoiser_sizes.py                 # 2 threads, batch 256, W=16
    python scripts/bench_denoiser_sizes.py --paper --threads 2
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_addon.core.diffusion import DDIMScheduler, DDPMScheduler  # noqa: E402
from refit_addon.core.model import (  # noqa: E402
    BodyPartCoordinator,
    DenoiserConfig,
    GuidedDenoiser,
    MotionDenoiser,
)

CONFIGS = {
    "default (d128 L4 H4 ffn512)": DenoiserConfig(),
    "d256 L4 H4 ffn512": DenoiserConfig(d_model=256),
    "wide (d256 L4 H8 ffn1024)": DenoiserConfig.wide(),
    "narrow-deep (d192 L8 H4 ffn384)": DenoiserConfig(d_model=192, n_layers=8, n_heads=4, ffn=384),
    "wide-shallow (d384 L2 H6 ffn768)": DenoiserConfig(d_model=384, n_layers=2, n_heads=6, ffn=768),
}
NEW_FRAMES = 14  # a 16-frame window holds 2 context frames and 14 new ones


def timed(fn, min_iters: int, min_seconds: float, warmup: int = 2) -> float:
    """Seconds per call: the fastest of at least min_iters calls (and at least min_seconds).
    The minimum, as timeit advises: other processes on 2 cores only ever add time."""
    for _ in range(warmup):
        fn()
    times = []
    start = time.perf_counter()
    while len(times) < min_iters or time.perf_counter() - start < min_seconds:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


class OtherLoad:
    """CPU time that other processes took while a measurement ran, in cores (Linux only).

    The figures are only worth reporting when this stays near 0: with another process on the
    2 cores, two OpenMP threads spin and wait for each other and a run can be 10x slower.
    """

    def __enter__(self):
        self.busy, self.own, self.wall = _busy_seconds(), time.process_time(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        busy = _busy_seconds()
        wall = time.perf_counter() - self.wall
        self.cores = None if busy is None else max(0.0, busy - self.busy - (time.process_time() - self.own)) / wall

    def __str__(self):
        return "n/a" if self.cores is None else f"{self.cores:.2f}"


def _busy_seconds() -> float | None:
    try:
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:9]]
    except (OSError, ValueError):
        return None
    idle = ticks[3] + ticks[4]  # idle + iowait
    return (sum(ticks) - idle) / os.sysconf("SC_CLK_TCK")


def inputs(config: DenoiserConfig, B: int, W: int):
    f = config.n_features
    return (
        torch.randn(B, W, f),
        torch.rand(B, W, f) * 2 - 1,
        torch.randint(0, 100, (B,)),
        torch.rand(B) * 0.9,
        torch.nn.functional.normalize(torch.randn(B, config.text_dim), dim=-1),
    )


def bench_training(config: DenoiserConfig, B: int, W: int, iters: int, seconds: float):
    model = MotionDenoiser(config).train()
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4, weight_decay=0.01)
    x_t, source, t, progress, text = inputs(config, B, W)
    target = torch.rand(B, W, config.n_features) * 2 - 1

    def fwd_bwd():
        loss = torch.nn.functional.mse_loss(model(x_t, source, t, progress, text), target)
        model.zero_grad(set_to_none=True)
        loss.backward()

    def train_step():
        fwd_bwd()
        optimizer.step()

    return B / timed(fwd_bwd, iters, seconds), B / timed(train_step, iters, seconds)


def bench_sampling(config: DenoiserConfig, W: int, seconds: float):
    torch.manual_seed(0)
    model = MotionDenoiser(config).eval()
    coordinator = BodyPartCoordinator(config).eval()
    x, source, _, progress, text = inputs(config, 1, W)
    null = torch.zeros(config.text_dim)

    @torch.inference_mode()
    def one_call():
        GuidedDenoiser(model, source, progress, text, null, 3.0)(x, 50)

    def coordinator_grad():
        xg = x.detach().requires_grad_(True)
        torch.autograd.grad(coordinator(xg, torch.tensor([5])).sum(), xg)

    def sampler(scheduler):
        @torch.inference_mode()
        def run():
            sample = torch.randn(x.shape)
            denoiser = GuidedDenoiser(model, source, progress, text, null, 3.0)
            for t in scheduler.timesteps:
                out = denoiser(sample, t)
                noise = torch.randn(sample.shape) if scheduler.stochastic else None
                sample = scheduler.step(out, t, sample, noise=noise)
                sample[:, :2] = source[:, :2]  # clean context frames, as the engine does

        return run

    results = {
        "guided call (batch 2)": timed(one_call, 20, seconds),
        "coordinator grad (batch 1)": timed(coordinator_grad, 20, seconds),
    }
    for name, scheduler, steps in [
        ("DDIM 10", DDIMScheduler(), 10),
        ("DDIM 20", DDIMScheduler(), 20),
        ("DDPM 100", DDPMScheduler(), 100),
    ]:
        scheduler.set_timesteps(steps)
        results[f"window, {name}"] = timed(sampler(scheduler), 3, seconds, warmup=1)
    return results


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--frames", type=int, default=16)
    parser.add_argument("--iters", type=int, default=5, help="timed training steps, at least")
    parser.add_argument("--seconds", type=float, default=2.0, help="per measurement, at least")
    parser.add_argument("--paper", action="store_true", help="also the paper's size (slow)")
    parser.add_argument("--no-sampling", action="store_true")
    args = parser.parse_args()

    torch.set_num_threads(args.threads)
    configs = dict(CONFIGS)
    if args.paper:
        configs["paper (d512 L6 H16 ffn2048)"] = DenoiserConfig.paper()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"batch {args.batch}, W={args.frames}")

    print(f"\n{'training':34s} {'params':>8s} {'fwd+bwd win/s':>14s} {'+AdamW win/s':>13s}"
          f" {'others (cores)':>15s}")
    for name, config in configs.items():
        n_params = sum(p.numel() for p in MotionDenoiser(config).parameters())
        with OtherLoad() as load:
            fb, step = bench_training(config, args.batch, args.frames, args.iters, args.seconds)
        print(f"{name:34s} {n_params / 1e6:7.2f}M {fb:14.0f} {step:13.0f} {load!s:>15s}", flush=True)

    if args.no_sampling:
        return
    print(f"\nsampling one window (guidance w=3, {NEW_FRAMES} new frames a window)")
    for name, config in configs.items():
        with OtherLoad() as load:
            results = bench_sampling(config, args.frames, args.seconds)
        print(f"{name}  (others: {load} cores)")
        for what, seconds in results.items():
            rate = (f"{NEW_FRAMES / seconds:8.1f} new frames/s" if what.startswith("window")
                    else f"{1 / seconds:8.0f} calls/s")
            print(f"  {what:28s} {seconds * 1e3:9.2f} ms  {rate}", flush=True)


if __name__ == "__main__":
    main()
