"""The MotionReFit denoiser and body-part coordinator, in plain PyTorch.

Follows appendix B.4 and C.1 of "Dynamic Motion Blending for Versatile Motion Editing"
(CVPR 2025) and the authors' released inference code:

    x_t (B,W,84) --Linear--+                        condition token =
                           +-- frames (B,W,d)         Linear(text) + MLP(sin(1000 p)) + MLP(sin(t))
    source (B,W,84) -Linear+
    [cond, frames] + learned positions -> pre-norm Transformer encoder -> drop cond -> Linear -> (B,W,84)

What the network outputs (x0 or epsilon) is the scheduler's business (diffusion.py); the
model is the same either way. Two departures from the release, both deliberate:
- The text encoder is all-MiniLM-L6-v2 (384-d, text.py) instead of CLIP, so its embedding is
  projected by a Linear instead of being added with a fixed 1/10 scale.
- The sentence embedding is standardized per dimension over the training instructions
  before the Linear (buffers text_mean / text_std; the null text, zeros, stays zero): the
  instructions' embeddings share most of their direction, and raw, the difference that
  matters reached the condition token too weakly to learn (model card, "Design choices,
  measured").
- Noisy and source frames are combined by a plain learned sum, not the release's
  (a + b) * sqrt(d) / 2: the two Linear layers learn any scale a constant would give, and
  in a pre-norm Transformer a large constant on the residual stream only shrinks every
  block's relative contribution at initialisation.

Also here: classifier-free guidance in one batched forward (``GuidedDenoiser``), and a
self-describing safetensors checkpoint (weights + config + normalisation + text-encoder id).
No bpy.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn


@dataclass
class DenoiserConfig:
    n_joints: int = 28  # keypoints per frame, xyz each: 84 numbers
    d_model: int = 128  # sized for 2 CPU cores (paper: 512); see cpu()
    n_layers: int = 4  # paper: 6 (released config: 8)
    n_heads: int = 4  # head width 32, as the paper's 16 heads of 32
    ffn: int = 512  # feed-forward width (paper/release: 2048)
    dropout: float = 0.1
    text_dim: int = 384  # all-MiniLM-L6-v2 (the paper's CLIP ViT-B/32: 512)
    max_frames: int = 16  # window length at 10 fps: 2 context frames + 14 new

    def __post_init__(self):
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model={self.d_model} is not divisible by n_heads={self.n_heads}")

    @property
    def n_features(self) -> int:
        return 3 * self.n_joints

    @classmethod
    def paper(cls) -> "DenoiserConfig":
        """The paper's size (appendix B.4): d=512, 6 layers, 16 heads, FFN 2048; ~20M parameters."""
        return cls(d_model=512, n_layers=6, n_heads=16, ffn=2048)

    @classmethod
    def wide(cls) -> "DenoiserConfig":
        """Twice the default's width (d=256, 8 heads, FFN 1024, 4 layers): the shipped model's,
        widened from a cpu() one and trained on (model card, "The instruction space")."""
        return cls(d_model=256, n_heads=8, ffn=1024)

    @classmethod
    def cpu(cls) -> "DenoiserConfig":
        """The default, sized for 2 CPU cores: d=128, 4 layers, FFN 512, 0.94M parameters.

        Measured on the shared 2-core machine (batch 256, W=16, forward + backward, 1 thread,
        other jobs running): 528 windows/s, against 310 for d=256 (2.5M parameters) and 328 for
        d=192; scripts/bench_denoiser_sizes.py measures more. A new model's first training
        budget is a few CPU hours, so steps matter more than width there.
        """
        return cls()


# ----------------------------------------------------------------------------- blocks


def sinusoidal_embedding(x: Tensor, dim: int, max_period: float = 10000.0) -> Tensor:
    """(B,) -> (B, dim): the Transformer position code, for the diffusion step and progress."""
    half = dim // 2
    freqs = torch.exp(
        -math.log(max_period) * torch.arange(half, dtype=torch.float32, device=x.device) / half
    )  # (half,)
    args = x.float()[:, None] * freqs[None]  # (B, half)
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=-1)  # (B, 2*half)
    if dim % 2:
        emb = nn.functional.pad(emb, (0, 1))
    return emb


class Dense(nn.Module):
    """y = x @ weight + bias with ``weight`` stored (in, out), the transpose of nn.Linear's.

    A sampling step multiplies 17-34 rows at a time, and there the layout rules: on the
    project's 2-core machine (MKL, one thread), 17 rows through the 512 -> 128 feed-forward
    output took 37 us with the weight stored (in, out) against 192 us for nn.Linear's (out, in),
    and 14 against 45 us for the 128 -> 84 output layer. A training batch (thousands of rows)
    runs as fast either way. Initialized as nn.Linear is.

    ``pack`` adds an inference path: the weight reordered once for oneDNN's matmul, used while
    autograd is off and the weight is as packed. On the AMD EPYC machines of this project MKL's
    float32 matmul of 34 rows ran at about half oneDNN's (model card, "Speed").
    """

    def __init__(self, n_in: int, n_out: int):
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_out).uniform_(-bound, bound))
        self._packed: tuple[Tensor, int] | None = None   # (oneDNN weight, weight._version packed)

    def forward(self, x: Tensor) -> Tensor:
        if self._packed is not None and not torch.is_grad_enabled() and self._packed[1] == self.weight._version:
            return torch.ops.mkldnn._linear_pointwise(x, self._packed[0], self.bias, "none", [], "")
        y = torch.addmm(self.bias, x.reshape(-1, x.shape[-1]), self.weight)
        return y.view(*x.shape[:-1], y.shape[-1])

    def pack(self, rows: int) -> None:
        """Reorder the weight for oneDNN, tuned for ``rows`` rows a call (any count works)."""
        weight = self.weight.detach().t().contiguous()   # oneDNN takes nn.Linear's (out, in)
        self._packed = (torch.ops.mkldnn._reorder_linear_weight(weight, rows), self.weight._version)


def pack_for_inference(module: nn.Module, rows: int) -> bool:
    """Give every Dense layer of ``module`` oneDNN's packed weight (``Dense.pack``), when this
    torch has it and it gives addmm's numbers (a probe checks, to 1e-4 of the output's scale);
    -> whether it did. Call it once the weights are final: a later in-place change of a weight
    falls back to addmm for that layer."""
    layers = [m for m in module.modules() if isinstance(m, Dense)]
    if not layers or not torch.backends.mkldnn.is_available():
        return False
    try:
        with torch.no_grad():
            for layer in layers:
                layer.pack(rows)
            probe = torch.randn(rows, layers[0].weight.shape[0], generator=torch.Generator().manual_seed(0))
            packed = layers[0](probe)
            plain = torch.addmm(layers[0].bias, probe, layers[0].weight)
        if (packed - plain).abs().max() <= 1e-4 * plain.abs().max().clamp_min(1.0):
            return True
    except (AttributeError, RuntimeError):   # a torch without oneDNN's linear ops
        pass
    for layer in layers:
        layer._packed = None
    return False


class ScalarEmbedding(nn.Module):
    """A scalar per sample -> (B, d): sinusoid(scale * s) -> Linear-SiLU-Linear (authors' form).

    scale = 1 for the step t (0..99); 1000 for the progress p in [0, 1), so the sinusoid
    sees p at a resolution of 1/1000 of the clip instead of a few barely different angles.
    """

    def __init__(self, d_model: int, scale: float = 1.0):
        super().__init__()
        self.d_model = d_model
        self.scale = scale
        self.mlp = nn.Sequential(Dense(d_model, d_model), nn.SiLU(), Dense(d_model, d_model))

    def forward(self, s: Tensor) -> Tensor:
        return self.mlp(sinusoidal_embedding(s * self.scale, self.d_model))  # (B, d)


class Block(nn.Module):
    """Pre-norm Transformer block: x + attention(norm(x)), then x + MLP(norm(x)), GELU.

    The function of nn.TransformerEncoderLayer(norm_first=True, activation="gelu"), with dropout
    in the same three places, written out on ``Dense`` layers: a sampling step's forward took
    about a fifth less time than through the PyTorch layer's fused inference path (the weights'
    model card gives the figures).
    """

    def __init__(self, d_model: int, n_heads: int, ffn: int, dropout: float):
        super().__init__()
        self.n_heads = n_heads
        self.dropout = dropout
        self.norm1 = nn.LayerNorm(d_model)
        self.qkv = Dense(d_model, 3 * d_model)
        self.proj = Dense(d_model, d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.ffn_in = Dense(d_model, ffn)
        self.ffn_out = Dense(ffn, d_model)

    def forward(self, x: Tensor) -> Tensor:
        B, N, d = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(B, N, 3, self.n_heads, d // self.n_heads).permute(2, 0, 3, 1, 4)
        attended = nn.functional.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0)
        x = x + self._drop(self.proj(attended.transpose(1, 2).reshape(B, N, d)))  # attended: (B, H, N, d/H)
        return x + self._drop(self.ffn_out(self._drop(nn.functional.gelu(self.ffn_in(self.norm2(x))))))

    def _drop(self, x: Tensor) -> Tensor:
        return nn.functional.dropout(x, self.dropout) if self.training else x


class Backbone(nn.Module):
    """Learned positions + pre-norm Transformer encoder over [condition token, frames]."""

    def __init__(self, config: DenoiserConfig):
        super().__init__()
        self.config = config
        d = config.d_model
        # position 0 is the condition token, 1..max_frames the frames
        self.pos = nn.Parameter(torch.randn(1, config.max_frames + 1, d) * 0.02)
        self.blocks = nn.ModuleList(Block(d, config.n_heads, config.ffn, config.dropout)
                                    for _ in range(config.n_layers))
        self.norm = nn.LayerNorm(d)  # pre-norm blocks leave the residual stream unnormalised

    def forward(self, cond: Tensor, frames: Tensor) -> Tensor:
        B, W, d = frames.shape  # cond: (B, d)
        if W > self.config.max_frames:
            raise ValueError(f"window of {W} frames, the model takes at most {self.config.max_frames}")
        h = torch.cat([cond[:, None], frames], dim=1) + self.pos[:, : W + 1]  # (B, 1+W, d)
        for block in self.blocks:
            h = block(h)
        return self.norm(h)  # (B, 1+W, d)


# ----------------------------------------------------------------------------- models


class MotionDenoiser(nn.Module):
    """f(x_t, source, t, p, text) -> (B, W, 84): the edited window's x0 or noise."""

    def __init__(self, config: DenoiserConfig):
        super().__init__()
        self.config = config
        d, f = config.d_model, config.n_features
        self.motion_in = Dense(f, d)  # the noisy motion x_t
        self.source_in = Dense(f, d)  # the original motion being edited
        self.text_in = Dense(config.text_dim, d)
        self.register_buffer("text_mean", torch.zeros(config.text_dim))
        self.register_buffer("text_std", torch.ones(config.text_dim))
        self.progress_emb = ScalarEmbedding(d, scale=1000.0)
        self.step_emb = ScalarEmbedding(d)
        self.backbone = Backbone(config)
        self.out = Dense(d, f)

    def forward(
        self, x_t: Tensor, source: Tensor, t: Tensor, progress: Tensor, text_emb: Tensor
    ) -> Tensor:
        # x_t, source: (B, W, 84); t: (B,) long; progress: (B,) in [0, 1); text_emb: (B, 384)
        return self.denoise(x_t, self.step_emb(t), self.condition(source, progress, text_emb))

    def condition(self, source: Tensor, progress: Tensor, text_emb: Tensor) -> tuple[Tensor, Tensor]:
        """What stays fixed over a window's sampling steps: the source frames' features
        (B, W, d) and the text + progress part of the condition token (B, d)."""
        return self.source_in(source), self.text_in(self.standardize_text(text_emb)) + self.progress_emb(progress)

    def denoise(self, x_t: Tensor, step: Tensor, condition: tuple[Tensor, Tensor]) -> Tensor:
        """One step's prediction given ``condition(source, progress, text_emb)`` and the step's
        token ``step = step_emb(t)`` (B, d)."""
        source_frames, cond = condition
        frames = self.motion_in(x_t) + source_frames  # (B, W, d), learned sum
        h = self.backbone(cond + step, frames)  # (B, 1+W, d)
        return self.out(h[:, 1:])  # (B, W, 84), condition token dropped

    def standardize_text(self, text_emb: Tensor) -> Tensor:
        """(B, 384) -> per-dimension standard scores; the null text (all zeros) stays zeros."""
        null = (text_emb == 0).all(dim=-1, keepdim=True)  # (B, 1)
        return torch.where(null, torch.zeros_like(text_emb), (text_emb - self.text_mean) / self.text_std)

    @torch.no_grad()
    def set_text_statistics(self, embeddings: Tensor) -> None:
        """Standardize by these (N, 384) instruction embeddings (the training bank); a floor
        of half the median spread keeps rare dimensions from blowing up unseen text."""
        std = embeddings.std(dim=0)
        self.text_mean.copy_(embeddings.mean(dim=0))
        self.text_std.copy_(std.clamp_min(0.5 * float(std.median())))


class BodyPartCoordinator(nn.Module):
    """D(x_t, t) -> (B,) logit of P(composed): was this noised window stitched from several
    motions? Its gradient steers the last sampling steps towards coherent bodies (appendix B.6, C.4).
    Same backbone config as the denoiser; the step token tells it how noisy x_t is."""

    def __init__(self, config: DenoiserConfig):
        super().__init__()
        self.config = config
        d = config.d_model
        self.motion_in = Dense(config.n_features, d)
        self.step_emb = ScalarEmbedding(d)
        self.backbone = Backbone(config)
        self.head = nn.Sequential(Dense(d, d), nn.GELU(), Dense(d, 1))

    def forward(self, x: Tensor, t: Tensor) -> Tensor:
        # x: (B, W, 84); t: (B,) long
        h = self.backbone(self.step_emb(t), self.motion_in(x))  # (B, 1+W, d)
        pooled = h[:, 1:].mean(dim=1)  # (B, d), mean over frames
        return self.head(pooled).squeeze(-1)  # (B,)


#: The progress indicator lies in [0, 0.9) (appendix B.4): the largest value, in training and editing alike.
MAX_PROGRESS = 0.9 - 1e-6


# --------------------------------------------------------------------------- guidance

HORIZONTAL = (1.0, 0.0, 1.0)  # the axes a body travels along; model space is Y up


def travel_part(x: Tensor) -> Tensor:
    """The part of (..., W, 84) that moves every joint of a frame alike horizontally: where the
    body goes, as opposed to its pose. Features are per-axis scaled, so it is the joint mean on
    the horizontal axes."""
    joints = x.unflatten(-1, (-1, 3))  # (..., W, J, 3)
    travel = joints.mean(dim=-2, keepdim=True) * x.new_tensor(HORIZONTAL)  # (..., W, 1, 3)
    return travel.expand_as(joints).flatten(-2)


def pose_noise(shape: tuple[int, ...], generator: torch.Generator | None = None) -> Tensor:
    """Standard normal noise of ``shape`` (..., W, 84) with its travel part removed.

    Samplers draw the pose, not where the body goes: a travel drawn for each window (in the
    starting noise or a DDPM step's) adds up over a clip's windows like a random walk, and the
    body ends metres off the path the source and the instruction give."""
    noise = torch.randn(shape, generator=generator)
    return noise - travel_part(noise)


class GuidedDenoiser:
    """Classifier-free guidance (Ho & Salimans 2022) for one window: u + w (c - u), in ONE
    batched forward per step (of the conditional branch alone at w = 1).

    Only the text differs between the branches (null text = zeros, as in training's 10%
    text dropout); source motion and progress condition both (appendix C.1). w = 0 gives the
    unconditional output, w = 1 the conditional one, the paper uses w = 3. progress may be a
    scalar for the whole batch. A call returns whatever the model predicts (x0 or epsilon).
    The two branches' conditions are computed here, once per window, not at every step
    (``MotionDenoiser.condition``), and so are the step tokens (``step_tokens``).

    ``guidance`` is one w, or one per keypoint ((28,) array): a style is guided harder on the
    upper body than on the legs (``engine.STYLE_SHARES``). Where the body goes is not
    extrapolated: the travel part of (c - u) (``travel_part``) is guided at min(w, 1), the
    smallest w of the keypoints. Extrapolating it 3x turned "walk like an old man" (40% shorter
    steps in the training pairs) into walking backwards.
    """

    def __init__(self, model: MotionDenoiser, source: Tensor, progress: Tensor | float, text_emb: Tensor,
                 null_emb: Tensor, guidance: float | Tensor):
        B = source.shape[0]
        progress = _per_sample(progress, B, source.dtype, source.device)  # (B,)
        null_emb = null_emb.to(text_emb).expand(B, -1) if null_emb.dim() == 1 else null_emb  # (B, 384)
        self.model = model
        guidance = torch.as_tensor(guidance, dtype=source.dtype, device=source.device)
        self.guidance = guidance.repeat_interleave(3) if guidance.dim() else guidance   # (84,) or ()
        self.travel_guidance = self.guidance.min().clamp(max=1.0)
        # w = 1 is the conditional prediction itself (u + 1 (c - u), travel included): one
        # branch, half the work. It is what a speed gets at the default w = 3.
        self.branches = 1 if bool((self.guidance == 1.0).all()) else 2
        texts = text_emb if self.branches == 1 else torch.cat([text_emb, null_emb])
        self.condition = model.condition(torch.cat([source] * self.branches), torch.cat([progress] * self.branches),
                                         texts)
        self._steps: Tensor | None = None

    def __call__(self, x_t: Tensor, t: Tensor | int) -> Tensor:
        B = x_t.shape[0]
        step = self.step_tokens(_per_sample(t, B, torch.long, x_t.device))  # (B, d)
        if self.branches == 1:
            return self.model.denoise(x_t, step, self.condition)
        out = self.model.denoise(torch.cat([x_t, x_t]), torch.cat([step, step]), self.condition)  # (2B, W, 84)
        cond, uncond = out.chunk(2)  # (B, W, 84) each
        change = cond - uncond
        travel = travel_part(change)
        return uncond + self.guidance * (change - travel) + self.travel_guidance * travel

    def step_tokens(self, t: Tensor) -> Tensor:
        """(B,) steps -> (B, d) ``step_emb(t)``, from a table of every step up to the noisiest
        asked for, made in one batch: a window's sampling goes through them all, and all 100
        took 0.3-1.3 ms where each step's own 2 rows took 0.3-0.5 (a step's forward: 4-6 ms)."""
        need = int(t.max()) + 1
        if self._steps is None or len(self._steps) < need:
            self._steps = self.model.step_emb(torch.arange(need, device=t.device))
        return self._steps[t]


def _per_sample(value: Tensor | float | int, B: int, dtype: torch.dtype, device) -> Tensor:
    value = torch.as_tensor(value, dtype=dtype, device=device)
    return value.expand(B) if value.dim() == 0 else value


# ------------------------------------------------------------------------- checkpoint

CHECKPOINT_FORMAT = "refit-checkpoint/1"


def save_checkpoint(
    path: str | os.PathLike,
    modules: dict[str, nn.Module],
    config: dict,
    extra_metadata: dict | None = None,
    fp16: bool = False,
) -> None:
    """Write modules' weights as one safetensors file that describes itself.

    Tensors are named "<module>.<parameter>" (e.g. "denoiser.out.weight"). The metadata
    holds JSON strings: "config" (e.g. {"denoiser": asdict(DenoiserConfig), "scheduler": ...}),
    and each extra_metadata entry (normalisation stats, text-encoder id, training step...),
    so load_checkpoint needs nothing else. fp16 halves the file (floating tensors only).
    """
    tensors = {}
    for name, module in modules.items():
        if not name or "." in name:
            raise ValueError(f"module name {name!r} must be non-empty and contain no '.'")
        for key, value in module.state_dict().items():
            value = value.detach().cpu()
            if fp16 and value.is_floating_point():
                value = value.half()
            tensors[f"{name}.{key}"] = value.contiguous()

    metadata = {
        "format": CHECKPOINT_FORMAT,
        "modules": list(modules),
        "config": config,
        "dtype": "float16" if fp16 else "float32",
    }
    for key, value in (extra_metadata or {}).items():
        if key in metadata:
            raise ValueError(f"extra_metadata may not override {key!r}")
        metadata[key] = value
    _write(path, tensors, {key: json.dumps(value, default=_to_json) for key, value in metadata.items()})


def add_checkpoint_metadata(path: str | os.PathLike, extra: dict, out: str | os.PathLike | None = None) -> None:
    """Write the checkpoint at ``path`` to ``out`` (default: itself) with ``extra`` metadata
    entries added or replaced, its tensors as they are (what a network was found to do best,
    measured after training)."""
    from safetensors import safe_open

    with safe_open(os.fspath(path), framework="pt") as f:
        metadata = dict(f.metadata())
        tensors = {key: f.get_tensor(key) for key in f.keys()}
    metadata.update({key: json.dumps(value, default=_to_json) for key, value in extra.items()})
    _write(out if out is not None else path, tensors, metadata)


def _write(path: str | os.PathLike, tensors: dict[str, Tensor], metadata: dict[str, str]) -> None:
    from safetensors.torch import save_file

    path = os.fspath(path)
    tmp = path + ".tmp"
    save_file(tensors, tmp, metadata=metadata)
    os.replace(tmp, path)  # a crash mid-write leaves the previous checkpoint intact


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, dict[str, Tensor]], dict]:
    """-> ({module name: state dict}, metadata with every JSON value decoded).

    fp16 tensors come back as float32, ready for load_state_dict on a float32 module.
    """
    from safetensors import safe_open

    with safe_open(os.fspath(path), framework="pt") as f:
        raw = f.metadata() or {}
        tensors = {key: f.get_tensor(key) for key in f.keys()}
    metadata = {key: json.loads(value) for key, value in raw.items()}
    if metadata.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path} is not a ReFit checkpoint (format={metadata.get('format')!r})")

    state_dicts: dict[str, dict[str, Tensor]] = {name: {} for name in metadata["modules"]}
    for key, value in tensors.items():
        name, param = key.split(".", 1)
        if value.dtype in (torch.float16, torch.bfloat16):
            value = value.float()
        state_dicts[name][param] = value
    return state_dicts, metadata


def _to_json(value):
    """json.dumps fallback: numpy / torch arrays and scalars (e.g. normalisation stats)."""
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    if isinstance(value, Tensor):
        return value.detach().cpu().tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
