"""Does the demo's style instruction change the demo walk's style, by the style measure?

The measure (``training/style_measure.py``: trained on the train split's real Bandai Namco
walks only) reads the demo walk's frames of the last default edit, the source against the
result, for a few seeds. The edit is the demo's: its default instructions over the 150-frame
procedural walk (the keypoints of the walk the demo keys on its character), DDIM, Continue
Path, as the add-on runs them.

    python scripts/demo_style.py [--cache cache/refit_data] [--seeds 0 1 2] [--edit FIRST:LAST:TEXT ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from demo import DEFAULT_EDITS, DEFAULT_FRAMES, FPS  # noqa: E402
from refit_batch import parse_edit  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepared training cache")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--edit", action="append", type=parse_edit, metavar="FIRST:LAST:TEXT",
                    help="the demo's edits instead of its defaults (repeatable; the last one is read)")
    args = ap.parse_args(argv)

    import torch

    from refit_addon.core import engine
    from refit_addon.core.procedural import walk_keypoints
    from refit_addon.training.motion_cache import MotionCache
    from refit_addon.training.style_measure import STYLES, StyleMeasure

    torch.set_num_threads(1)
    measure = StyleMeasure.train(MotionCache.load(args.cache))
    edits = args.edit or list(DEFAULT_EDITS)
    spans = [(first - 1, last - 1, text) for first, last, text in edits]     # scene frames 1..N -> 0-based
    first, last, text = spans[-1]
    walk = walk_keypoints(DEFAULT_FRAMES, fps=FPS).astype(np.float32)
    editor = engine.default_editor()

    def row(label, joints):
        logp = measure.log_probabilities(joints[first:last + 1], fps=FPS)
        print(f"{label:<10} reads {measure.style(joints[first:last + 1], fps=FPS):<10} "
              + " ".join(f"{s} {v:6.1f}" for s, v in zip(STYLES, logp)))

    print(f"frames {first + 1}-{last + 1} of the demo walk, '{text}'; log-probability per style:")
    row("source", walk)
    for seed in args.seeds:
        row(f"seed {seed}", editor.edit(walk, FPS, spans, sampler="ddim", seed=seed, continue_path=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
