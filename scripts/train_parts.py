"""Train the part predictor (core/parts.py) on the cache's instructions and export it.

    python scripts/prepare_data.py --data ../shared/data --out cache/refit_data
    python scripts/train_parts.py --cache cache/refit_data

Targets: ``training.parts.part_targets`` (the masks the training samples carry, and whether
the instruction restyles the whole motion). A tenth of the strings is held out first and the
errors on them printed; then the model is trained again on every string, scored on phrasings
written by hand (``training.parts.PARAPHRASES``) and written (fp16 safetensors) to --out.
About a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.parts import (PARTS_PATH, RESTYLE, read_instructions,  # noqa: E402
                                    moves_from_probabilities, save_part_predictor)
from refit_addon.core.text import TextEncoder  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.parts import PARAPHRASES, paraphrase_scores, part_targets, train_part_predictor  # noqa: E402


def errors(model, embeddings: torch.Tensor, targets: np.ndarray) -> tuple[float, float, float]:
    """(mean absolute error per keypoint, share of strings with a keypoint off by more than 0.5,
    share of strings read wrong as restyling or not)."""
    p = model.probabilities(embeddings)
    off = np.abs(moves_from_probabilities(p[:, :RESTYLE]) - targets[:, :RESTYLE])
    misread = (p[:, RESTYLE] > 0.5) != (targets[:, RESTYLE] > 0.5)
    return float(off.mean()), float((off > 0.5).any(1).mean()), float(misread.mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--out", type=Path, default=PARTS_PATH)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    cache = MotionCache.load(args.cache)
    strings, targets, weights = part_targets(cache)
    encoder = TextEncoder(cache_path=args.cache / "text_embeddings.npz")
    embeddings = torch.from_numpy(encoder.encode(strings))
    held = np.random.default_rng(args.seed).permutation(len(strings))[: len(strings) // 10]
    train = np.setdiff1d(np.arange(len(strings)), held)
    check = train_part_predictor(embeddings[train], torch.from_numpy(targets[train]), torch.from_numpy(weights[train]),
                                 args.steps, seed=args.seed)
    (t_mae, t_wrong, t_restyle), (h_mae, h_wrong, h_restyle) = errors(check, embeddings[train], targets[train]), \
        errors(check, embeddings[held], targets[held])
    print(f"{len(strings)} instructions ({int(targets[:, RESTYLE].sum())} restyle); trained on 90%: error per "
          f"keypoint {t_mae:.4f}, strings with a keypoint off by > 0.5: {t_wrong:.2%}, restyling read wrong: "
          f"{t_restyle:.2%}; held-out 10%: {h_mae:.4f}, {h_wrong:.2%}, {h_restyle:.2%}")
    model = train_part_predictor(embeddings, torch.from_numpy(targets), torch.from_numpy(weights), args.steps,
                                 seed=args.seed)
    texts = [text for text, _ in PARAPHRASES]
    moves, restyles = read_instructions(model, encoder, texts)
    full, leak = paraphrase_scores(moves)
    print(f"{len(PARAPHRASES)} phrasings written by hand (training.parts.PARAPHRASES): the named part moves "
          f"fully in {full:.0%}; {leak:.0%} of the edit reaches the other keypoints on average; read as "
          f"restyling: " + ", ".join(f"'{t}' {v:.2f}" for t, v in zip(texts, restyles) if v > 0.01))
    save_part_predictor(args.out, model, TextEncoder.ENCODER_ID,
                        {"instructions": len(strings), "steps": args.steps, "held_out_error": h_mae,
                         "held_out_wrong_share": h_wrong, "held_out_restyle_wrong_share": h_restyle,
                         "paraphrases_fully_moved": full,
                         "paraphrases_leak": leak})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
