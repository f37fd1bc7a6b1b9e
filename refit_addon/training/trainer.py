"""Training the editing model: denoiser + body-part coordinator, resumable, on a time budget.

One step (appendix B.4, B.6, C.1, with the cheap wins of a small diffusion model; the numbers
behind each choice are in the model card, refit_addon/weights/README.md, "Design choices,
measured"):
- a batch of canonical, normalized windows from the sampler (style / body part / fine-grained
  / identity triplets); the target is learned as a residual over the source, divided by its
  RMS per axis (``measure_residual_scale``), so that an edit is at the noise's scale;
- t uniform over the 100 steps, and half the windows (``high_noise_share``) from the noisiest
  30%, where x_t shows almost nothing of the edit and it must come from the instruction;
  x_t = q(x_t | x0), context frames kept clean, x0 MSE on the new frames only (as MDM),
  each window's divided by max(its residual's mean square, ``relative_floor``), so that a
  small edit (a head turn) weighs as much as a body-part swap;
- the instruction dropped to the null text 10% of the time (classifier-free guidance);
- the coordinator learns composed (MotionCutMix) vs real windows at the noise of the last
  20 steps, from the same batch;
- AdamW, linear warm-up then linear decay over the run, an EMA of the denoiser's weights,
  which is what gets exported.
Runs on CPU (both cores), CUDA when present, and under torchrun (DDP, gloo or nccl).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from ..core.diffusion import DDPMScheduler, SchedulerConfig
from ..core.engine import save_editor
from ..core.model import BodyPartCoordinator, DenoiserConfig, MotionDenoiser
from .sampler import MCM_RATIO


@dataclass
class TrainConfig:
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    coordinator_layers: int = 2          # the coordinator's backbone depth (width as the denoiser)
    batch_size: int = 256
    lr: float = 5e-4
    weight_decay: float = 0.01
    warmup_steps: int = 500
    total_steps: int = 60_000            # the schedule's length; a run may stop earlier (minutes)
    text_dropout: float = 0.1
    ema_decay: float = 0.999
    coordinator_steps: int = 20          # noise levels the coordinator sees: the last 20 steps
    mcm_ratio: float = MCM_RATIO
    relative_floor: float | None = 0.003   # each window's loss / max(its residual's mean square, floor)
    high_noise_share: float = 0.5        # share of windows whose step is drawn from the noisiest 30%
    velocity_weight: float = 0.0         # + this x the error of the change's frame-to-frame steps (MDM's L_vel)
    seed: int = 0
    # x0 clamp for the residual divided by measure_residual_scale: 99.9% of its values lie
    # within +-8.3 (largest 23, MotionCutMix and speed), so +-10 only catches a runaway sample
    scheduler: SchedulerConfig = field(default_factory=lambda: SchedulerConfig(clip_sample=10.0))

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        d = dict(d)
        d["denoiser"] = DenoiserConfig(**d["denoiser"])
        d["scheduler"] = SchedulerConfig(**d["scheduler"])
        return cls(**d)


def _distributed() -> tuple[int, int]:
    if "RANK" in os.environ and not torch.distributed.is_initialized():
        backend = "nccl" if torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    if torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


class Trainer:
    """Holds the models, optimizers and state; `run(minutes)` trains and checkpoints."""

    def __init__(self, config: TrainConfig, sampler, text_embeddings: torch.Tensor, state_dir: Path,
                 *, stats, context: int = 2, device: str | None = None, log=print):
        self.rank, self.world = _distributed()
        self.config = config
        self.sampler = sampler
        self.stats = stats            # the normalization the sampler applies; exported with the weights
        self.context = context
        if device is None:
            device = f"cuda:{self.rank % torch.cuda.device_count()}" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        self.text = text_embeddings.to(self.device)
        self.state_dir = Path(state_dir)
        self.log = log if self.rank == 0 else (lambda *a, **k: None)
        torch.manual_seed(config.seed)
        self.denoiser = MotionDenoiser(config.denoiser).to(self.device)
        self.denoiser.set_text_statistics(self.text)
        coord_cfg = DenoiserConfig(**{**asdict(config.denoiser), "n_layers": config.coordinator_layers})
        self.coordinator = BodyPartCoordinator(coord_cfg).to(self.device)
        self.ema = MotionDenoiser(config.denoiser).to(self.device)
        self.ema.load_state_dict(self.denoiser.state_dict())
        self.ema.requires_grad_(False)
        self.scheduler = DDPMScheduler(**asdict(config.scheduler))
        params = list(self.denoiser.parameters()) + list(self.coordinator.parameters())
        self.optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
        self.step = 0
        self._residual_scale: torch.Tensor | None = None   # a state or weights may bring one
        self.generator = torch.Generator(device="cpu").manual_seed(config.seed * 1000 + self.rank)
        self._train_denoiser, self._train_coordinator = self.denoiser, self.coordinator
        if self.world > 1:
            from torch.nn.parallel import DistributedDataParallel as DDP

            ids = [self.device.index] if self.device.type == "cuda" else None
            self._train_denoiser = DDP(self.denoiser, device_ids=ids)
            self._train_coordinator = DDP(self.coordinator, device_ids=ids)

    @property
    def residual_scale(self) -> torch.Tensor:
        """(3,) what the residual is divided by: from the resumed state or weights, else measured
        on first use (every rank reaches that in its first train_step, and takes rank 0's)."""
        if self._residual_scale is None:
            scale = measure_residual_scale(self.sampler, self.context, batch_size=self.config.batch_size)
            self._residual_scale = scale.to(self.device)
            if self.world > 1:
                torch.distributed.broadcast(self._residual_scale, 0)
        return self._residual_scale

    @residual_scale.setter
    def residual_scale(self, value: torch.Tensor) -> None:
        self._residual_scale = value.to(self.device)

    # -- state ----------------------------------------------------------------------------------

    @property
    def state_path(self) -> Path:
        return self.state_dir / "train_state.pt"

    def save_state(self) -> None:
        if self.rank != 0:
            return
        self.state_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.state_path.with_suffix(".tmp")
        torch.save({"config": _config_dict(self.config), "step": self.step,
                    "denoiser": self.denoiser.state_dict(), "coordinator": self.coordinator.state_dict(),
                    "ema": self.ema.state_dict(), "optimizer": self.optimizer.state_dict(),
                    "generator": self.generator.get_state(), "torch_rng": torch.get_rng_state(),
                    "normalization": self.stats.to_dict(), "residual_scale": self.residual_scale.cpu(),
                    "sampler_rng": self.sampler.rng.bit_generator.state}, tmp)
        os.replace(tmp, self.state_path)

    def load_state(self) -> bool:
        """Resume from state_dir if a state is there (and was made with the same model config)."""
        if not self.state_path.exists():
            return False
        state = torch.load(self.state_path, map_location=self.device, weights_only=False)
        if state["config"]["denoiser"] != asdict(self.config.denoiser):
            raise ValueError(f"{self.state_path} holds a different model config; use another --state dir")
        if state["normalization"] != self.stats.to_dict():
            raise ValueError(f"{self.state_path} was trained with other normalization stats than this cache's "
                             "(the cache was rebuilt); use another --state dir")
        self.denoiser.load_state_dict(state["denoiser"])
        self.coordinator.load_state_dict(state["coordinator"])
        self.ema.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])               # dropout masks
        self.sampler.rng.bit_generator.state = state["sampler_rng"]
        self.residual_scale = state["residual_scale"].to(self.device)
        self.step = state["step"]
        if self.rank:   # the state holds rank 0's random streams; the others restart theirs
            self.generator.manual_seed(self.config.seed * 1000 + self.rank + 7919 * self.step)
            self.sampler.rng = np.random.default_rng([self.config.seed, self.rank, self.step])
        return True

    def init_from(self, path: Path) -> None:
        """Start from exported weights (``export``'s file, e.g. the shipped model) instead of
        scratch: denoiser, EMA, coordinator, residual scale and the step, so the learning-rate
        schedule goes on; the optimizer's moments start afresh. For a machine without the state."""
        from ..core.model import load_checkpoint

        states, meta = load_checkpoint(path)
        if meta["config"]["denoiser"] != asdict(self.config.denoiser):
            raise ValueError(f"{path} holds a different model config than this run's")
        self.denoiser.load_state_dict(states["denoiser"])
        self.ema.load_state_dict(states["denoiser"])
        self.coordinator.load_state_dict(states["coordinator"])
        self.residual_scale = torch.tensor(meta["config"]["residual_scale"], device=self.device)
        self.step = int(meta.get("train_steps", 0))

    def export(self, path: Path, *, window: int, extra: dict | None = None) -> None:
        if self.rank == 0:
            save_editor(path, self.ema, self.coordinator, self.stats, self.config.scheduler, window=window,
                        context=self.context, residual_scale=self.residual_scale.tolist(), fp16=True,
                        extra={"train_steps": self.step, **(extra or {})})

    # -- training -------------------------------------------------------------------------------

    def learning_rate(self) -> float:
        c = self.config
        if self.step < c.warmup_steps:
            return c.lr * (self.step + 1) / c.warmup_steps
        return c.lr * max(0.02, 1 - (self.step - c.warmup_steps) / max(c.total_steps - c.warmup_steps, 1))

    def sample_steps(self, b: int) -> torch.Tensor:
        """(b,) diffusion steps: uniform, and a ``high_noise_share`` from the noisiest 30%, where
        x_t shows almost nothing of the edit and the model must take it from the text."""
        c, g = self.config, self.generator
        T = c.scheduler.num_train_timesteps
        t = torch.randint(0, T, (b,), generator=g)
        if c.high_noise_share:
            high = torch.rand(b, generator=g) < c.high_noise_share
            t = torch.where(high, torch.randint(int(0.7 * T), T, (b,), generator=g), t)
        return t

    def train_step(self, batch: dict) -> dict[str, float]:
        c, dev, g = self.config, self.device, self.generator
        source = batch["source"].to(dev)                      # (B, W, 84) normalized canonical
        target = batch["target"].to(dev)
        context = self.context
        b = source.shape[0]
        residual = (target - source) / self.residual_scale.repeat(source.shape[-1] // 3)
        t = self.sample_steps(b).to(dev)
        noise = torch.randn(residual.shape, generator=g).to(dev)
        x_t = self.scheduler.add_noise(residual, noise, t)
        x_t[:, :context] = residual[:, :context]              # clean context, as at inference
        text = self.text[batch["text_index"].to(dev)]
        drop = torch.rand(b, generator=g).to(dev) < c.text_dropout
        text = torch.where(drop[:, None], torch.zeros_like(text), text)
        pred = self._train_denoiser(x_t, source, t, batch["progress"].to(dev).float(), text)
        error = pred - residual
        per = error[:, context:].square().mean((1, 2))
        weighed = per
        if c.velocity_weight:   # a style lives in how the limbs move; from the last context frame on
            weighed = per + c.velocity_weight * error[:, context - 1:].diff(dim=1).square().mean((1, 2))
        if c.relative_floor is None:
            denoise_loss = weighed.mean()
        else:
            energy = residual[:, context:].square().mean((1, 2))
            denoise_loss = (weighed / energy.clamp_min(c.relative_floor)).mean()

        t_c = torch.randint(0, c.coordinator_steps, (b,), generator=g).to(dev)
        x_c = self.scheduler.add_noise(target, torch.randn(target.shape, generator=g).to(dev), t_c)
        logits = self._train_coordinator(x_c, t_c)
        composed = batch["composed"].to(dev).float()
        coord_loss = F.binary_cross_entropy_with_logits(logits, composed)

        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate()
        self.optimizer.zero_grad(set_to_none=True)
        (denoise_loss + coord_loss).backward()
        torch.nn.utils.clip_grad_norm_(self.denoiser.parameters(), 1.0)
        self.optimizer.step()
        with torch.no_grad():
            d = c.ema_decay if self.step > c.warmup_steps else 0.0
            for pe, p in zip(self.ema.parameters(), self.denoiser.parameters()):
                pe.mul_(d).add_(p.detach(), alpha=1 - d)
        self.step += 1
        acc = ((logits > 0).float() == composed).float().mean()
        return {"loss": denoise_loss.item(), "mse": per.mean().item(), "coord_bce": coord_loss.item(),
                "coord_acc": acc.item()}

    def run(self, minutes: float, *, log_every: int = 50, save_every_minutes: float = 5.0) -> dict:
        """Train until the time budget or total_steps; checkpoint on the way and at the end."""
        self.denoiser.train()
        self.coordinator.train()
        start = last_save = time.monotonic()
        deadline = start + minutes * 60
        sums: dict[str, float] = {}
        n = 0
        history = self.state_dir / "train_log.jsonl"
        while time.monotonic() < deadline and self.step < self.config.total_steps:
            stats = self.train_step(self.sampler.sample(self.config.batch_size))
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            n += 1
            if self.step % log_every == 0:
                row = {"step": self.step, "lr": self.learning_rate(),
                       "windows_per_s": n * self.config.batch_size * self.world / (time.monotonic() - start),
                       **{k: v / n for k, v in sums.items()}}
                self.log(json.dumps({k: round(v, 5) if isinstance(v, float) else v for k, v in row.items()}),
                         flush=True)
                if self.rank == 0:
                    self.state_dir.mkdir(parents=True, exist_ok=True)
                    with history.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                sums, n, start = {}, 0, time.monotonic()
            if time.monotonic() - last_save > save_every_minutes * 60:
                self.save_state()
                last_save = time.monotonic()
        self.save_state()
        return {"step": self.step}


def measure_residual_scale(sampler, context: int, batches: int = 8, batch_size: int = 256) -> torch.Tensor:
    """(3,) RMS per axis of target - source over the new frames of a few batches.

    The residual is learned divided by this: unscaled, its RMS is ~0.23 of the normalized
    motion's (fine-grained edits ~0.1), so against unit noise the edit would be decided only
    in the last few steps. The sampler's generator is rewound, so the run's batches stay the
    same."""
    state = sampler.rng.bit_generator.state
    squares = []
    for _ in range(batches):
        b = sampler.sample(batch_size)
        r = (b["target"] - b["source"])[:, context:]
        squares.append(r.reshape(-1, 3).double().square().mean(0))
    sampler.rng.bit_generator.state = state
    return torch.stack(squares).mean(0).sqrt().clamp_min(1e-3).float()


def _config_dict(config: TrainConfig) -> dict:
    d = asdict(config)
    return json.loads(json.dumps(d))
