"""Choose, for one editing model, the training instruction each style's edits follow.

A style edit follows a known instruction of the style the instruction reader reads
(``understanding.KnownInstructions.follow``). The network renders some wordings of a style far
more often than others (model card, "Does a style instruction reach its style?"). So for
each style the style measure knows (``training/style_measure.py``, dataset-2), every training
instruction for it that names no content ("move ...", "do it ...") edits ``--screen``
validation walks; the
``--finalists`` reached most often edit every validation walk and ``--train-walks`` train
walks; the one reached most often (ties: the higher mean log-probability of the style) is
written into the checkpoint's metadata ("style_instructions"), which the engine reads. No
test-split walk is used: ``evaluate_phrasings.py`` measures the choice on those.

    python scripts/choose_style_instructions.py --cache ../cache/refit_data [--weights W] [--out W]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH, STYLE_INSTRUCTIONS, Editor  # noqa: E402
from refit_addon.core.model import add_checkpoint_metadata  # noqa: E402
from refit_addon.core.understanding import KnownInstructions  # noqa: E402
from refit_addon.training.instructions import asked_edit, style_instructions  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.style_measure import STYLES, StyleMeasure, walk_takes  # noqa: E402

NO_CONTENT = "any"   # a content with no verbs of its own: only the generic "move", "do it"


def reached(editor: Editor, measure: StyleMeasure, walks, style: str, text: str, sampler: str) -> tuple[float, float]:
    """(share of ``walks`` whose edit by ``text`` reads as ``style``, mean log-probability of it)."""
    k = STYLES.index(style)
    hits, logp = [], []
    for _, motion in walks:
        edited = editor.edit(motion, 10.0, [(0, len(motion) - 1, text)], sampler=sampler, seed=0)
        lp = measure.log_probabilities(edited)
        hits.append(int(np.argmax(lp)) == k)
        logp.append(float(lp[k]))
    return float(np.mean(hits)), float(np.mean(logp))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT.parent / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint to choose for")
    ap.add_argument("--out", type=Path, help="checkpoint to write (default: --weights, replaced atomically)")
    ap.add_argument("--screen", type=int, default=2, help="validation walks every candidate edits")
    ap.add_argument("--finalists", type=int, default=8, help="candidates per style edited on every chosen walk")
    ap.add_argument("--train-walks", type=int, default=6, help="train-split walks the finalists edit too")
    ap.add_argument("--sampler", default="ddim")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    cache, editor, known = MotionCache.load(args.cache), Editor(args.weights), KnownInstructions.load()
    measure = StyleMeasure.train(cache)
    val = [(c, m.astype(np.float32)) for c, m in walk_takes(cache, "val") if c.style == "normal"]
    train = [(c, m.astype(np.float32)) for c, m in walk_takes(cache, "train") if c.style == "normal"]
    final_walks = val + train[:args.train_walks]
    print(f"{len(val)} validation and {len(final_walks) - len(val)} train walks", flush=True)
    chosen, start = {}, time.perf_counter()
    for style in STYLES[1:]:
        asks = asked_edit(("style", "normal", style, NO_CONTENT))
        candidates = [t for t in style_instructions("normal", style, NO_CONTENT)
                      if known.row.get(t) is not None and known.asks[known.row[t]] == asks]
        screened = sorted(((reached(editor, measure, val[:args.screen], style, t, args.sampler), t)
                           for t in candidates), reverse=True)
        shares = [share for (share, _), _ in screened]
        print(f"{style}: {len(candidates)} candidates reach it on {np.mean(shares):.0%} of {args.screen} "
              f"screening walks on average; {np.mean(np.array(shares) == 1):.0%} on every one", flush=True)
        screened = screened[:args.finalists]
        finals = sorted(((reached(editor, measure, final_walks, style, t, args.sampler), t)
                         for _, t in screened), reverse=True)
        (share, logp), text = finals[0]
        chosen[asks] = {"text": text, "walks_reached": round(share, 4), "walks": len(final_walks),
                        "candidates": len(candidates)}
        print(f"{style}: '{text}' reached on {share:.0%} of {len(final_walks)} walks (mean log p {logp:.2f}; "
              f"next: {', '.join(f'{t!r} {s:.0%}' for (s, _), t in finals[1:4])}) "
              f"[{len(candidates)} candidates, {time.perf_counter() - start:.0f} s]", flush=True)

    add_checkpoint_metadata(args.weights, {STYLE_INSTRUCTIONS: chosen}, args.out)
    print(f"wrote {args.out or args.weights}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
