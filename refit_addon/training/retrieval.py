"""A small contrastive motion encoder: the embedding behind the benchmark's retrieval and FID.

MotionFix and MotionReFit score edits with TMR's motion encoder (appendix C.6), which we
cannot download; this stands in for it. A 1D conv net embeds 16-frame windows of
canonical, normalized keypoints (the editing model's own input space, each window
canonicalized by its first frame) into 256-d unit vectors; a clip's embedding is the
normalized mean over its windows at stride 8, so clips of any length compare.

Training (``train_encoder``, scripts/train_retrieval.py; training split only) is InfoNCE
between two augmented views of each window (re-timed by up to ±10 %, scaled by up to ±5 %,
1 cm of noise) against every other window of the batch. A batch holds the source windows
of the training sampler together with their edited targets (style, body part and
fine-grained tasks, no "keep"), so each edit is a hard negative of its source: the encoder
has to tell an arm raised 15 degrees higher apart from the original, not only a wave from a
walk, which is what edited-to-source and edited-to-target retrieval ask of it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..core import WEIGHTS_DIR
from ..core import keypoints as kp
from ..core.canonical import NormalizationStats, blender_to_model
from ..core.model import load_checkpoint, save_checkpoint
from .sampler import WindowSampler, canonicalize_pair

#: The retrieval encoder sees more composed motion than the editor trains on (the benchmark's
#: body-part triplets are composed): its own share, not the editor's sampler.MCM_RATIO.
RETRIEVAL_MCM_RATIO = 0.3
ENCODER_PATH = WEIGHTS_DIR / "retrieval_encoder.safetensors"
#: Tasks whose targets differ from their sources: the hard negatives of training.
TRAIN_TASKS = {"style": 0.4, "fine": 0.6, "keep": 0.0}


@dataclass(frozen=True)
class EncoderConfig:
    n_features: int = 3 * kp.NUM_KEYPOINTS
    width: int = 128
    dilations: tuple[int, ...] = (1, 2, 4)   # residual conv blocks; receptive field 15 of 16 frames
    dim: int = 256                           # embedding size
    window: int = 16                         # frames at 10 fps, as the editing model's windows
    stride: int = 8                          # between a clip's windows


class MotionEncoder(nn.Module):
    """(B, window, 84) canonical normalized windows -> (B, dim) unit embeddings."""

    def __init__(self, config: EncoderConfig = EncoderConfig()):
        super().__init__()
        self.config = config
        w = config.width
        self.inp = nn.Conv1d(config.n_features, w, 3, padding=1)
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.GroupNorm(1, w), nn.GELU(), nn.Conv1d(w, w, 3, padding=d, dilation=d))
            for d in config.dilations)
        self.out = nn.Linear(2 * w, config.dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.inp(x.transpose(1, 2))                            # (B, width, T)
        for block in self.blocks:
            h = h + block(h)
        pooled = torch.cat([h.mean(dim=2), h.amax(dim=2)], dim=1)  # (B, 2 width)
        return F.normalize(self.out(pooled), dim=-1)


class MotionEmbedder:
    """A trained encoder with its normalization: motions in, embeddings out."""

    def __init__(self, encoder: MotionEncoder, stats: NormalizationStats):
        self.encoder = encoder.eval().requires_grad_(False)
        self.stats = stats

    @classmethod
    def load(cls, path: str | Path = ENCODER_PATH) -> "MotionEmbedder":
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"retrieval encoder not found at {path}; train it with "
                                    "scripts/train_retrieval.py")
        states, meta = load_checkpoint(path)
        config = meta["config"]["encoder"]
        encoder = MotionEncoder(EncoderConfig(**{**config, "dilations": tuple(config["dilations"])}))
        encoder.load_state_dict(states["encoder"])
        return cls(encoder, NormalizationStats.from_dict(meta["normalization"]))

    def save(self, path: str | Path, extra: dict | None = None) -> None:
        save_checkpoint(path, {"encoder": self.encoder}, {"encoder": asdict(self.encoder.config)},
                        {"normalization": self.stats.to_dict(), **(extra or {})}, fp16=True)

    def encode_windows(self, windows: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, window, 28, 3) model-space metres, each canonicalized here by its own first frame."""
        windows = np.asarray(windows, dtype=np.float64)
        canon, _ = canonicalize_pair(windows, windows)
        x = torch.from_numpy(self.stats.normalize(canon)).float().reshape(len(windows), windows.shape[1], -1)
        return self.encoder(x)

    @torch.no_grad()
    def embed(self, motions: list[np.ndarray]) -> np.ndarray:
        """(N, dim) float64 unit embeddings of (T, 28, 3) Blender-world motions at 10 fps."""
        cfg = self.encoder.config
        windows, owner = [], []
        for i, motion in enumerate(motions):
            model = blender_to_model(np.asarray(motion, dtype=np.float64))
            last = max(len(model) - cfg.window, 0)
            for start in sorted(set(range(0, last + 1, cfg.stride)) | {last}):
                idx = np.minimum(np.arange(start, start + cfg.window), len(model) - 1)  # short clips: hold the end
                windows.append(model[idx])
                owner.append(i)
        emb = self.encode_windows(np.stack(windows)).double()
        sums = torch.zeros(len(motions), cfg.dim, dtype=torch.float64).index_add_(0, torch.tensor(owner), emb)
        return F.normalize(sums, dim=-1).numpy()


# ---------------------------------------------------------------------------------------------
# Training


def augment(windows: torch.Tensor, generator: torch.Generator, speed: float = 0.1, scale: float = 0.05,
            noise_m: float = 0.01) -> torch.Tensor:
    """A random view of (B, T, 28, 3) model-space windows: re-timed, rescaled, noisy.

    Re-timing resamples the window at times c + (k - c) * s about a random centre c, with
    s in [1 - speed, 1 + speed] (linear interpolation, the ends held), so a view is the same
    motion a little faster or slower; no mirroring: left and right edits must stay apart.
    """
    B, T = windows.shape[:2]
    u = torch.rand(B, 3, generator=generator, dtype=windows.dtype)
    s, centre = 1 + speed * (2 * u[:, :1] - 1), u[:, 1:2] * (T - 1)
    times = (centre + (torch.arange(T, dtype=windows.dtype) - centre) * s).clamp(0, T - 1)   # (B, T)
    i0 = times.floor().long().clamp(max=T - 2)
    frac = (times - i0)[..., None, None]
    rows = torch.arange(B)[:, None]
    out = (1 - frac) * windows[rows, i0] + frac * windows[rows, i0 + 1]
    out = out * (1 + scale * (2 * u[:, 2, None, None, None] - 1))
    return out + noise_m * torch.randn(out.shape, generator=generator, dtype=windows.dtype)


def info_nce(a: torch.Tensor, b: torch.Tensor, temperature: float) -> torch.Tensor:
    """Symmetric InfoNCE: row i of ``a`` must pick row i of ``b`` among all rows, and back."""
    logits = a @ b.T / temperature
    labels = torch.arange(len(a))
    return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))


def _views(embedder: MotionEmbedder, batch: dict, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Both views' embeddings of every source and target window of a sampler batch (2B, dim)."""
    windows = torch.cat([batch["source"], batch["target"]]).double()
    windows = windows.reshape(len(windows), windows.shape[1], kp.NUM_KEYPOINTS, 3)
    return tuple(embedder.encode_windows(augment(windows, generator).numpy()) for _ in range(2))


def train_encoder(cache, *, minutes: float = 4.0, batch_size: int = 256, lr: float = 1e-3,
                  temperature: float = 0.07, seed: int = 0, config: EncoderConfig = EncoderConfig(),
                  log: Callable[[str], None] = print) -> tuple[MotionEmbedder, dict]:
    """Train on the cache's training split for ``minutes``; -> embedder and validation scores."""
    from .metrics import retrieval_scores

    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    train = WindowSampler(cache, "train", config.window, mcm_ratio=RETRIEVAL_MCM_RATIO, task_weights=TRAIN_TASKS, seed=seed,
                          normalize=False)
    embedder = MotionEmbedder(MotionEncoder(config), cache.stats)
    encoder = embedder.encoder.train().requires_grad_(True)
    optimizer = torch.optim.AdamW(encoder.parameters(), lr=lr, weight_decay=0.01)
    val = WindowSampler(cache, "val", config.window, mcm_ratio=RETRIEVAL_MCM_RATIO, task_weights=TRAIN_TASKS, seed=seed + 1,
                        normalize=False).sample(512)

    start, step, budget = time.perf_counter(), 0, 60.0 * minutes
    while (elapsed := time.perf_counter() - start) < budget:
        for group in optimizer.param_groups:   # cosine decay over the time budget
            group["lr"] = lr * 0.5 * (1 + np.cos(np.pi * elapsed / budget))
        a, b = _views(embedder, train.sample(batch_size), generator)
        loss = info_nce(a, b, temperature)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        step += 1
        if step % 50 == 0:
            log(f"step {step}  {elapsed:5.0f} s  loss {loss.item():.3f}")

    encoder.eval().requires_grad_(False)
    with torch.no_grad():
        a, b = _views(embedder, val, torch.Generator().manual_seed(seed + 2))
    n = len(val["source"])
    # source[i] vs target[i]: is each window nearer its own other view than its edit's?
    own = (a * b).sum(-1)
    other = (a * b.roll(n, dims=0)).sum(-1)
    scores = {"steps": step, "val_view_retrieval": retrieval_scores(a.numpy(), b.numpy()),
              "val_pair_accuracy": float((own > other).double().mean() * 100)}
    return embedder, scores
