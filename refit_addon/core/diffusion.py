"""Noise schedule and samplers for the motion denoiser, in the style of diffusers.

Follows diffusers' schedulers (schedulers/scheduling_ddpm.py, scheduling_ddim.py): a
scheduler holds only the schedule (betas, alphas_cumprod, timesteps) and never sees the
model. The sampling loop is the caller's, and so are classifier-free guidance, the
coordinator's push and the clean context frames (appendix B.4, B.6):

    scheduler = DDIMScheduler()                  # same training schedule as DDPMScheduler
    scheduler.set_timesteps(10)
    x = torch.randn(B, W, 84, generator=g)
    denoiser = GuidedDenoiser(model, source, progress, text, null, 3.0)
    for t in scheduler.timesteps:
        out = denoiser(x, t)
        noise = torch.randn(x.shape, generator=g) if scheduler.stochastic else None
        x = scheduler.step(out, t, x, noise=noise)
        x[:, :2] = context                       # context frames stay clean

Both schedulers take the same ``step(model_output, t, sample, noise=None)`` and say what
they need: ``stochastic`` (whether a step adds noise, so the caller draws it) and
``variance(t)`` (what a step adds; classifier guidance scales its push by it).

Equations: Ho et al. 2020 "Denoising Diffusion Probabilistic Models" (DDPM), Song et al.
2021 "Denoising Diffusion Implicit Models" (DDIM), Nichol & Dhariwal 2021 "Improved DDPM"
(cosine schedule), Lin et al. 2024 "Common Diffusion Noise Schedules and Sample Steps are
Flawed" (trailing timesteps). Timesteps are 0-based as in diffusers: t = 0 is the least
noisy step and t = T-1 the last, noisiest one ("t = T" in the papers).

Why a cosine schedule, not the release's linear betas 1e-4..0.02: over only 100 steps the
linear betas sum to about 1.0, so alpha_bar_T = prod(1 - beta_t) ~ exp(-1.0) ~ 0.36 and x_T
still carries sqrt(0.36) = 60% of the signal. Sampling starts from pure N(0, I), a sample
the network never saw in training, so its first steps work off-distribution. The cosine
schedule ends at alpha_bar_T ~ 2e-7 (its last beta is clipped to 0.999): x_T is noise.
"linear" stays available to reproduce the release.

Why predict x0 ("sample") by default, not epsilon as the release does: at the noisiest
steps of a schedule that reaches noise, recovering x0 from an epsilon prediction divides
by sqrt(alpha_bar_t) (~5e-4 at t = T-1), multiplying the network's error by ~2000 before
the clamp to [-1, 1] hides it, while an x0 prediction is a bounded regression target at
every t. It also suits the residual formulation, where "no edit" is exactly x0 = 0; MDM
predicts x0 too (the comparison: model card, "Design choices, measured"). "epsilon" stays
available to reproduce the release.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class SchedulerConfig:
    num_train_timesteps: int = 100  # the paper's T
    schedule: str = "cosine"  # "cosine" reaches noise; "linear" (release) ends at alpha_bar ~ 0.36
    prediction_type: str = "sample"  # what the network outputs: "sample" (x0) or "epsilon"
    clip_sample: float | None = 1.0  # clamp predicted x0 to [-c, c] (data normalised to [-1, 1])


def make_betas(num_train_timesteps: int, schedule: str) -> Tensor:
    """(T,) float64 betas of the forward process q(x_t | x_{t-1})."""
    T = num_train_timesteps
    if schedule == "linear":  # Ho et al. 2020, sec. 4; the authors' release
        return torch.linspace(1e-4, 0.02, T, dtype=torch.float64)
    if schedule == "cosine":  # Nichol & Dhariwal 2021, eq. 17
        s = 0.008  # keeps beta_1 from being vanishingly small
        steps = torch.arange(T + 1, dtype=torch.float64) / T
        f = torch.cos((steps + s) / (1 + s) * math.pi / 2) ** 2
        alpha_bar = f / f[0]  # (T+1,), alpha_bar[0] = 1
        betas = 1 - alpha_bar[1:] / alpha_bar[:-1]
        return betas.clamp(max=0.999)  # their clip: the last beta would be 1 (singular)
    raise ValueError(f"unknown schedule {schedule!r}: use 'cosine' or 'linear'")


class _Scheduler:
    """What DDPM and DDIM share: the training schedule, noising, x0 recovery, timesteps."""

    def __init__(
        self,
        num_train_timesteps: int = 100,
        schedule: str = "cosine",
        prediction_type: str = "sample",
        clip_sample: float | None = 1.0,
    ):
        if prediction_type not in ("sample", "epsilon"):
            raise ValueError(f"unknown prediction_type {prediction_type!r}: 'sample' or 'epsilon'")
        self.config = SchedulerConfig(num_train_timesteps, schedule, prediction_type, clip_sample)
        self.betas = make_betas(num_train_timesteps, schedule)  # (T,) float64
        self.alphas = 1.0 - self.betas  # (T,)
        self.alphas_cumprod = torch.cumprod(self.alphas, dim=0)  # (T,) alpha_bar_t
        # (T+1,): index -1 is "before the first noising step", alpha_bar = 1
        self._alpha_bar_table = torch.cat([self.alphas_cumprod, torch.ones(1, dtype=torch.float64)])
        self.set_timesteps(num_train_timesteps)

    @property
    def num_train_timesteps(self) -> int:
        return self.config.num_train_timesteps

    @property
    def prediction_type(self) -> str:
        return self.config.prediction_type

    # ------------------------------------------------------------- training

    def add_noise(self, x0: Tensor, noise: Tensor, t: Tensor | int) -> Tensor:
        """Sample q(x_t | x0) = sqrt(alpha_bar_t) x0 + sqrt(1 - alpha_bar_t) noise (DDPM eq. 4)."""
        alpha_bar = self._alpha_bar(t, x0)  # (B, 1, ..) or scalar
        return alpha_bar.sqrt() * x0 + (1 - alpha_bar).sqrt() * noise

    def training_target(self, x0: Tensor, noise: Tensor) -> Tensor:
        """What the network should output for x_t = add_noise(x0, noise, t)."""
        return x0 if self.prediction_type == "sample" else noise

    def snr(self, t: Tensor | int) -> Tensor:
        """alpha_bar / (1 - alpha_bar): for Min-SNR loss weights (Hang et al. 2023)."""
        alpha_bar = self.alphas_cumprod[torch.as_tensor(t, device="cpu")]
        return alpha_bar / (1 - alpha_bar)

    # ------------------------------------------------------------- sampling

    def set_timesteps(self, num_inference_steps: int) -> None:
        """Pick the steps to sample with: evenly spaced, "trailing" so the first is T-1.

        diffusers' default "leading" spacing starts at T - T/n (e.g. 84 of 99 for 15 steps)
        and so never samples from the noise level it starts at (Lin et al. 2024, Table 2).
        """
        T = self.num_train_timesteps
        n = int(num_inference_steps)
        if not 1 <= n <= T:
            raise ValueError(f"num_inference_steps must be in [1, {T}], got {n}")
        steps = [int(math.floor(T - i * T / n + 0.5)) - 1 for i in range(n)]  # T-1 ... >= 0
        self.num_inference_steps = n
        self.timesteps = torch.tensor(steps, dtype=torch.long)  # (n,) descending
        self._prev = dict(zip(steps, steps[1:] + [-1]))  # t -> the step after it; -1 = x0

    def predict_x0(self, model_output: Tensor, t: Tensor | int, sample: Tensor) -> Tensor:
        """The network's estimate of x0 at step t, clamped to the data range."""
        if self.prediction_type == "sample":
            x0 = model_output
        else:  # invert DDPM eq. 4: x0 = (x_t - sqrt(1 - alpha_bar_t) eps) / sqrt(alpha_bar_t)
            alpha_bar = self._alpha_bar(t, sample)
            x0 = (sample - (1 - alpha_bar).sqrt() * model_output) / alpha_bar.sqrt()
        c = self.config.clip_sample
        return x0.clamp(-c, c) if c is not None else x0

    def _prev_timestep(self, t: int) -> int:
        if t not in self._prev:
            raise ValueError(f"t={t} is not one of the timesteps set by set_timesteps()")
        return self._prev[t]

    def _alpha_bar(self, t: Tensor | int, like: Tensor) -> Tensor:
        """alpha_bar_t as a tensor like `like`: 0-d for a scalar t, (B, 1, ..) for t of shape (B,).
        t = -1 means "before the first noising step": alpha_bar = 1."""
        t = torch.as_tensor(t, device="cpu", dtype=torch.long)
        alpha_bar = self._alpha_bar_table[t].to(device=like.device, dtype=like.dtype)
        if alpha_bar.dim() == 1:  # (B,) -> (B, 1, ..) to broadcast over frames and features
            alpha_bar = alpha_bar.view(-1, *([1] * (like.dim() - 1)))
        return alpha_bar


class DDPMScheduler(_Scheduler):
    """Ancestral DDPM sampling with the posterior variance beta~_t (Ho et al. 2020).

    With fewer steps than the training schedule (set_timesteps(n < T)), each step spans
    several training steps, as in diffusers: beta_t is replaced by 1 - alpha_bar_t / alpha_bar_prev.
    """

    stochastic = True

    def variance(self, t: int) -> float:
        """beta~_t = (1 - alpha_bar_prev) / (1 - alpha_bar_t) * beta_t (eq. 7): the variance
        step() adds; classifier guidance scales its push on the mean by it."""
        t = int(t)
        alpha_bar_t = float(self.alphas_cumprod[t])
        prev = self._prev_timestep(t)
        alpha_bar_prev = float(self.alphas_cumprod[prev]) if prev >= 0 else 1.0
        beta_t = 1 - alpha_bar_t / alpha_bar_prev
        return (1 - alpha_bar_prev) / (1 - alpha_bar_t) * beta_t

    def step(self, model_output: Tensor, t: Tensor | int, sample: Tensor, noise: Tensor | None = None) -> Tensor:
        """One reverse step x_t -> x_{t-1} ~ p(x_{t-1} | x_t) = q(x_{t-1} | x_t, x0_hat).

        ``noise``: the standard normal draw to add (diffusers' ``variance_noise``), required
        on every step but the last."""
        t = int(t)
        prev = self._prev_timestep(t)

        # 1. alphas and betas of this (possibly strided) step
        alpha_bar_t = float(self.alphas_cumprod[t])
        alpha_bar_prev = float(self.alphas_cumprod[prev]) if prev >= 0 else 1.0
        alpha_t = alpha_bar_t / alpha_bar_prev
        beta_t = 1 - alpha_t

        # 2. predicted x0 from the network's output (eq. 15 for epsilon), clamped to [-1, 1]
        x0 = self.predict_x0(model_output, t, sample)

        # 3. posterior mean mu~_t(x_t, x0) (eq. 7)
        x0_coef = math.sqrt(alpha_bar_prev) * beta_t / (1 - alpha_bar_t)
        xt_coef = math.sqrt(alpha_t) * (1 - alpha_bar_prev) / (1 - alpha_bar_t)
        mean = x0_coef * x0 + xt_coef * sample

        # 4. add noise of variance beta~_t (eq. 7; Algorithm 2, line 4); none on the last step
        if prev < 0:
            return mean
        if noise is None:
            raise ValueError("DDPMScheduler.step needs the noise to add (a standard normal draw like sample)")
        return mean + math.sqrt(self.variance(t)) * noise


class DDIMScheduler(_Scheduler):
    """Deterministic DDIM (eta = 0) over the same training schedule: 10-20 steps instead of 100,
    no retraining, and the same seed always gives the same motion."""

    stochastic = False

    def variance(self, t: int) -> float:
        """sigma_t^2 = 0 at eta = 0 (eq. 16): a step adds nothing."""
        self._prev_timestep(int(t))
        return 0.0

    def step(self, model_output: Tensor, t: Tensor | int, sample: Tensor, noise: Tensor | None = None) -> Tensor:
        """One step x_t -> x_prev along the deterministic DDIM path; ``noise`` is unused at eta = 0
        (as diffusers' ``variance_noise``)."""
        t = int(t)
        prev = self._prev_timestep(t)

        # 1. alpha_bar at this step and the next one to visit
        alpha_bar_t = float(self.alphas_cumprod[t])
        alpha_bar_prev = float(self.alphas_cumprod[prev]) if prev >= 0 else 1.0

        # 2. predicted x0, clamped to [-1, 1] ("predicted x0" term of eq. 12)
        x0 = self.predict_x0(model_output, t, sample)

        # 3. the noise direction consistent with x_t and the clamped x0 (eq. 12's eps_theta),
        #    so clamping moves x0 without pushing x_prev off the path through x_t
        eps = (sample - math.sqrt(alpha_bar_t) * x0) / math.sqrt(1 - alpha_bar_t)

        # 4. x_prev = sqrt(alpha_bar_prev) x0 + sqrt(1 - alpha_bar_prev) eps (eq. 12 with sigma_t = 0)
        return math.sqrt(alpha_bar_prev) * x0 + math.sqrt(1 - alpha_bar_prev) * eps
