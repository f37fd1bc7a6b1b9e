"""Do adjustments worded in ways training never saw work as well as the training wordings?

For each adjustment kind and direction with held-out phrasings (``training/heldout_phrasings.py``),
``--clips`` held-out clips of the split (locomotion for arm swing and speed; ones where the
amount fits, ``adjustments.feasible``) are edited over their whole length, once per phrasing:
``--train-phrasings`` training instructions that name no amount (they ask for the direction's
default amount, ``instructions.default_amount``) and every held-out phrasing, which names none
either. Success is the benchmark's (``metrics.fine_success``): the quantity moved the asked
way by at least half the default amount. Kick height is left out (its phrasings name no leg).

    python scripts/evaluate_phrasings.py --cache ../cache/refit_data [--split test] [--clips 6] [--out eval/]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH, Editor  # noqa: E402
from refit_addon.training import adjustments, body  # noqa: E402
from refit_addon.training.evaluation import AdjustmentSpec  # noqa: E402
from refit_addon.training.heldout_phrasings import ADJUSTMENT  # noqa: E402
from refit_addon.training.instructions import adjustment_instructions, default_amount  # noqa: E402
from refit_addon.training.metrics import fine_success  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.sampler import LOCOMOTION  # noqa: E402


def side_of(kind: str, text: str) -> str:
    """The side a phrasing names ("right hand"), "both" for the arms when it names none."""
    if "" in adjustments.KINDS[kind].sides:
        return ""
    return "left" if "left" in text else "right" if "right" in text else "both"


def clips_for(cache: MotionCache, split: str, kind: str, side: str, amount: float, n: int, rng) -> list[np.ndarray]:
    """(T, 28, 3) keypoints at 10 fps of ``n`` held-out clips an edit of ``amount`` fits."""
    ids = [i for i, c in enumerate(cache.clips) if c.split == split
           and (kind not in ("arm_swing", "speed") or c.content in LOCOMOTION)]
    out = []
    for i in rng.permutation(ids):
        deltas, root = cache.clip_motion(int(i))
        joints = body.keypoints(torch.from_numpy(deltas), torch.from_numpy(root))[:200]
        column = adjustments.KINDS[kind].amounts.index(amount)
        if adjustments.feasible(kind, joints[None], np.array([side], dtype=object))[0, column]:
            out.append(joints.numpy())
        if len(out) == n:
            break
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT.parent / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint")
    ap.add_argument("--split", default="test", choices=("test", "val"))
    ap.add_argument("--sampler", default="ddim")
    ap.add_argument("--clips", type=int, default=6, help="clips per kind and direction")
    ap.add_argument("--train-phrasings", type=int, default=3, help="training instructions per clip")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="write phrasings.md and phrasings.json here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    cache, editor, rng = MotionCache.load(args.cache), Editor(args.weights), np.random.default_rng(args.seed)
    start = time.perf_counter()
    rows, results = [], []
    for (kind, direction), heldout in ADJUSTMENT.items():
        if kind == "kick_height":
            continue
        spec = adjustments.KINDS[kind]
        amount = default_amount(kind, direction)
        by_side = {}
        for text in heldout:
            by_side.setdefault(side_of(kind, text), []).append(text)
        shares = {"training": [], "held-out": []}
        for side, texts in by_side.items():
            known = [t for t in adjustment_instructions(kind, amount, side, spec.amounts, spec.unit)
                     if "degrees" not in t and "centimetres" not in t]     # no amount named, as held-out
            for joints in clips_for(cache, args.split, kind, side, amount, args.clips, rng):
                ask = AdjustmentSpec(kind, side, amount, (0, len(joints)), amount)
                drawn = [known[i] for i in rng.choice(len(known), min(args.train_phrasings, len(known)), replace=False)]
                for group, phrasings in (("training", drawn), ("held-out", texts)):
                    for text in phrasings:
                        edited = editor.edit(joints.astype(np.float32), 10.0, [(0, len(joints) - 1, text)],
                                             sampler=args.sampler, seed=args.seed)
                        ok = fine_success(ask, joints, edited)
                        shares[group].append(ok)
                        results.append(dict(kind=kind, direction=direction, side=side, group=group, text=text,
                                            success=bool(ok)))
        t, h = (100.0 * np.mean(shares[g]) if shares[g] else float("nan") for g in ("training", "held-out"))
        rows.append(f"| {kind} {'+' if direction > 0 else '-'} ({amount:g}) | {t:.0f}% ({len(shares['training'])}) | "
                    f"{h:.0f}% ({len(shares['held-out'])}) | {h - t:+.0f} |")
    table = [f"# Adjustments with held-out phrasings ({args.split} split, {args.sampler}, {args.weights.name})", "",
             "| kind, direction (default amount) | training phrasings | held-out phrasings | difference |",
             "|---|---|---|---|", *rows]
    tg = [r["success"] for r in results if r["group"] == "training"]
    hg = [r["success"] for r in results if r["group"] == "held-out"]
    table.append(f"| all | {100 * np.mean(tg):.1f}% | {100 * np.mean(hg):.1f}% | {100 * (np.mean(hg) - np.mean(tg)):+.1f} |")
    table += ["", f"{len(results)} edits in {time.perf_counter() - start:.0f} s."]
    print("\n".join(table))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "phrasings.md").write_text("\n".join(table) + "\n")
        (args.out / "phrasings.json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
