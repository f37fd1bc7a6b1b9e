"""Train the ReFit editing model (denoiser + body-part coordinator) and export shipped weights.

Resumable: the training state lives in --state and the next run continues it. Each run
stops after --minutes, so one fits a CPU session or a 10-minute GPU lease, and exports the
EMA weights (fp16 safetensors with config, normalization and text-encoder id) to --out.

    python scripts/prepare_data.py --data ../shared/data --out cache/refit_data
    python scripts/train.py --cache cache/refit_data --minutes 60
    torchrun --nproc_per_node 2 scripts/train.py --cache cache/refit_data --minutes 60   # DDP
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH  # noqa: E402
from refit_addon.core.model import DenoiserConfig  # noqa: E402
from refit_addon.core.text import TextEncoder  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.sampler import CONTEXT, WindowSampler  # noqa: E402
from refit_addon.training.trainer import TrainConfig, Trainer  # noqa: E402

DEFAULTS = TrainConfig()   # the command line's defaults are the config's

MODEL_SIZES = {"cpu": DenoiserConfig.cpu(), "wide": DenoiserConfig.wide(), "paper": DenoiserConfig.paper()}


def text_embeddings(cache: MotionCache, cache_dir: Path) -> torch.Tensor:
    """Every instruction string of the cache, encoded once (and kept on disk)."""
    encoder = TextEncoder(cache_path=cache_dir / "text_embeddings.npz")
    emb = encoder.encode(list(cache.instructions))
    encoder.save_cache()
    return torch.from_numpy(emb).float()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--state", type=Path, default=None, help="training state folder (default: <cache>/train)")
    ap.add_argument("--out", type=Path, default=EDITOR_PATH, help="exported weights")
    ap.add_argument("--minutes", type=float, default=30.0, help="time budget of this run")
    ap.add_argument("--size", choices=sorted(MODEL_SIZES), default="cpu")
    ap.add_argument("--batch", type=int, default=DEFAULTS.batch_size)
    ap.add_argument("--lr", type=float, default=DEFAULTS.lr)
    ap.add_argument("--total-steps", type=int, default=DEFAULTS.total_steps, help="length of the learning-rate schedule")
    ap.add_argument("--mcm-ratio", type=float, default=DEFAULTS.mcm_ratio, help="share of MotionCutMix samples")
    ap.add_argument("--task-weights", nargs="+", default=[], metavar="TASK=W",
                    help="shares of the style, fine and keep samples (default: sampler.DEFAULT_TASK_WEIGHTS), "
                         "e.g. style=0.7 fine=0.25 keep=0.05")
    ap.add_argument("--kind-weights", nargs="+", default=[], metavar="KIND=W",
                    help="share of the fine-grained samples per adjustment kind (default 1 each), "
                         "e.g. speed=3 kick_height=3")
    ap.add_argument("--style-weights", nargs="+", default=[], metavar="STYLE=W",
                    help="factor on the style pairs' share per target style (default 1 each), e.g. active=3 tired=3")
    ap.add_argument("--relative-floor", type=float, default=DEFAULTS.relative_floor,
                    help="weigh each window's loss by 1 / max(its edit's mean square, this); 0: unweighted")
    ap.add_argument("--high-noise-share", type=float, default=DEFAULTS.high_noise_share,
                    help="share of windows trained at the noisiest 30%% of steps")
    ap.add_argument("--velocity-weight", type=float, default=DEFAULTS.velocity_weight,
                    help="add this x the error of the edit's frame-to-frame steps to the loss (0: none)")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    ap.add_argument("--seed", type=int, default=DEFAULTS.seed)
    ap.add_argument("--init-from", type=Path, default=None,
                    help="with no saved state: start from these exported weights (e.g. the shipped model)")
    ap.add_argument("--no-export", action="store_true", help="train and checkpoint only")
    ap.add_argument("--export-only", action="store_true", help="export the saved state's weights, no training")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    state_dir = args.state or args.cache / "train"

    cache = MotionCache.load(args.cache)
    config = TrainConfig(denoiser=MODEL_SIZES[args.size], batch_size=args.batch, lr=args.lr,
                         total_steps=args.total_steps, mcm_ratio=args.mcm_ratio, seed=args.seed,
                         relative_floor=args.relative_floor or None, high_noise_share=args.high_noise_share,
                         velocity_weight=args.velocity_weight)
    kind_weights = _pairs("--kind-weights", args.kind_weights)
    task_weights = _pairs("--task-weights", args.task_weights)
    style_weights = _pairs("--style-weights", args.style_weights)
    rank = int(__import__("os").environ.get("RANK", 0))
    sampler = WindowSampler(cache, "train", window=config.denoiser.max_frames, mcm_ratio=config.mcm_ratio,
                            task_weights=task_weights, kind_weights=kind_weights,
                            style_weights=style_weights, seed=config.seed * 7919 + rank)
    trainer = Trainer(config, sampler, text_embeddings(cache, args.cache), state_dir, stats=cache.stats,
                      context=CONTEXT)
    resumed = trainer.load_state()
    if not resumed and args.init_from:
        trainer.init_from(args.init_from)
    start = (f"resumed at step {trainer.step}" if resumed else
             f"new run from {args.init_from} (step {trainer.step})" if args.init_from else "new run")
    trainer.log(f"{start}; "
                f"{sum(p.numel() for p in trainer.denoiser.parameters()) / 1e6:.2f}M denoiser parameters; "
                f"device {trainer.device}, world size {trainer.world}; task weights {task_weights}; "
                f"kind weights {kind_weights}; style weights {style_weights}; "
                f"config {json.dumps(asdict(config.denoiser))}")
    if args.export_only and not resumed:
        raise SystemExit(f"no training state in {state_dir} to export")
    if not args.export_only:
        trainer.run(args.minutes)
    if not args.no_export:
        trainer.export(args.out, window=config.denoiser.max_frames,
                       extra={"train_data": "Bandai Namco Research Motion Dataset (CC BY-NC 4.0) + CMU mocap subset",
                              "mcm_ratio": config.mcm_ratio})
        trainer.log(f"exported {args.out} at step {trainer.step}")
    return 0


def _pairs(flag: str, items: list[str]) -> dict[str, float] | None:
    """NAME=WEIGHT items -> {name: weight}, None for none."""
    try:
        return {k: float(w) for k, w in (item.split("=") for item in items)} or None
    except ValueError:
        raise SystemExit(f"{flag} takes NAME=WEIGHT pairs, got {' '.join(items)}")


if __name__ == "__main__":
    raise SystemExit(main())
