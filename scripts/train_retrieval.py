"""Train the retrieval encoder behind evaluate.py's E2S / E2T retrieval and FID (training split only).

    python scripts/train_retrieval.py --cache cache/refit_data --minutes 4

Writes refit_addon/weights/retrieval_encoder.safetensors (fp16, with its config and the
cache's normalization) and prints validation scores (see refit_addon/weights/RETRIEVAL.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.retrieval import ENCODER_PATH, train_encoder  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--out", type=Path, default=ENCODER_PATH)
    ap.add_argument("--minutes", type=float, default=4.0)
    ap.add_argument("--batch", type=int, default=256, help="sampler pairs per step (2x windows)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    cache = MotionCache.load(args.cache)
    embedder, scores = train_encoder(cache, minutes=args.minutes, batch_size=args.batch, seed=args.seed)
    embedder.save(args.out, {"train_split": "train", "minutes": args.minutes, "validation": scores})
    print(json.dumps(scores, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
