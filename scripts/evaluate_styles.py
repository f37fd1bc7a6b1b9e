"""Does a style instruction reach its style? Training phrasings against held-out ones.

Each held-out normal walk of the split (Bandai dataset-2: walks and walking turns) is edited
over its whole length into each of the six other dataset-2 styles, once per phrasing:
``--train-phrasings`` of the instructions training used for that case
(``instructions.style_instructions``, drawn with the seed) and every held-out phrasing of
the style (``training/heldout_phrasings.py``, never trained on). The style measure
(``training/style_measure.py``, trained on the train split's real takes only) judges each
result; an edit succeeds when it reads as the style asked for. The measure's own accuracy on
the split's real takes is printed first.

    python scripts/evaluate_styles.py --cache ../cache/refit_data [--split test] [--sampler ddim] [--out eval/]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH, Editor  # noqa: E402
from refit_addon.training.heldout_phrasings import STYLE as HELDOUT_STYLE  # noqa: E402
from refit_addon.training.instructions import style_instructions, style_key  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.style_measure import STYLES, StyleMeasure, walk_takes  # noqa: E402


def phrasings(style: str, content: str, n_train: int, rng: np.random.Generator) -> dict[str, list[str]]:
    """{"training": n_train drawn training instructions, "held-out": every held-out phrasing}."""
    known = style_instructions("normal", style, content)
    return {"training": [known[i] for i in rng.choice(len(known), min(n_train, len(known)), replace=False)],
            "held-out": list(HELDOUT_STYLE[style_key(style)])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT.parent / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint")
    ap.add_argument("--split", default="test", choices=("test", "val"))
    ap.add_argument("--sampler", default="ddim")
    ap.add_argument("--train-phrasings", type=int, default=3, help="training instructions per walk and style")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, help="write styles.md and styles.json here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    cache = MotionCache.load(args.cache)
    start = time.perf_counter()
    measure = StyleMeasure.train(cache)
    real = [(clip, measure.style(motion)) for clip, motion in walk_takes(cache, args.split)]
    accuracy = {s: np.mean([p == c.style for c, p in real if c.style == s]) for s in STYLES}
    lines = [f"# Style instructions on held-out walks ({args.split} split, {args.sampler}, "
             f"{args.weights.name})", "",
             f"Style measure: trained in {time.perf_counter() - start:.1f} s on the train split's real takes; "
             f"on the {len(real)} real takes of the {args.split} split it names "
             f"{sum(p == c.style for c, p in real)} right "
             f"({', '.join(f'{s} {100 * a:.0f}%' for s, a in accuracy.items())}).", ""]
    print("\n".join(lines))

    editor = Editor(args.weights)
    rng = np.random.default_rng(args.seed)
    walks = [(clip, motion) for clip, motion in walk_takes(cache, args.split) if clip.style == "normal"]
    results = []           # (style, group, text, walk, read as)
    start = time.perf_counter()
    for clip, motion in walks:
        for style in STYLES[1:]:
            for group, texts in phrasings(style, clip.content, args.train_phrasings, rng).items():
                for text in texts:
                    edited = editor.edit(motion.astype(np.float32), 10.0, [(0, len(motion) - 1, text)],
                                         sampler=args.sampler, seed=args.seed)
                    results.append((style, group, text, clip.name, measure.style(edited)))
    seconds = time.perf_counter() - start

    def share(rows):
        return 100.0 * np.mean([asked == got for asked, _, _, _, got in rows]) if rows else float("nan")

    by = defaultdict(list)
    for r in results:
        by[(r[0], r[1])].append(r)
    table = ["| style | training phrasings | held-out phrasings | difference |", "|---|---|---|---|"]
    for style in STYLES[1:]:
        t, h = share(by[(style, "training")]), share(by[(style, "held-out")])
        table.append(f"| {style} | {t:.0f}% ({len(by[(style, 'training')])}) | {h:.0f}% "
                     f"({len(by[(style, 'held-out')])}) | {h - t:+.0f} |")
    t_all = share([r for r in results if r[1] == "training"])
    h_all = share([r for r in results if r[1] == "held-out"])
    table.append(f"| all | {t_all:.1f}% | {h_all:.1f}% | {h_all - t_all:+.1f} |")
    per_text = defaultdict(list)
    for r in results:
        per_text[(r[0], r[1], r[2])].append(r[4])
    worst = sorted(per_text.items(), key=lambda kv: np.mean([g == kv[0][0] for g in kv[1]]))[:8]
    tail = ["", f"{len(walks)} walks x 6 styles, {len(results)} edits in {seconds:.0f} s. Phrasings that reached "
            "their style least often (share, what they read as most):"]
    for (style, group, text), got in worst:
        common = max(set(got), key=got.count)
        tail.append(f"- {style}, {group}: '{text}' {100 * np.mean([g == style for g in got]):.0f}% (mostly {common})")
    print("\n".join(table + tail))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "styles.md").write_text("\n".join(lines + table + tail) + "\n")
        (args.out / "styles.json").write_text(json.dumps({
            "split": args.split, "sampler": args.sampler, "weights": str(args.weights),
            "measure_accuracy": {s: float(a) for s, a in accuracy.items()},
            "edits": [dict(zip(("style", "group", "text", "walk", "read_as"), r)) for r in results]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
