"""Calibrate when ReFit says it does not know an instruction, and measure how it reads text.

    python scripts/calibrate_understanding.py [--markdown]

Reads every held-out phrasing (``training/heldout_phrasings.py``: never in training), a sample
of the training instructions, and the unknown text (nonsense, requests that are no motion
edit, other languages) through ``core/understanding.py``. Prints, per group, the nearest
known instruction's similarity (min / median / max), the share read as known at
``KNOWN_SIMILARITY`` and at other thresholds, the share whose kind matches the phrasing's,
the share read as asking for what the phrasing asks for (``Reading.asks``; a speed read
only as "a change of speed" is not right), and the threshold that best separates held-out
phrasings from unknown text (balanced accuracy). Changes nothing: the threshold in
``core/understanding.py`` is set by hand from it.
"""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

THRESHOLDS = (0.45, 0.5, 0.55, 0.6, 0.65, 0.7)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--training-sample", type=int, default=200)
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from refit_addon.core import understanding
    from refit_addon.core.engine import default_editor
    from refit_addon.training import heldout_phrasings as hp

    editor = default_editor()
    known = understanding.KnownInstructions.load()   # the editor's table
    random.seed(0)
    groups = {f"held-out {g}": (texts, hp.expected_kind(g)) for g, texts in hp.heldout().items()}
    asks = {**hp.asks(), **dict(zip(known.texts, known.asks))}
    sample = random.sample(range(len(known.texts)), args.training_sample)
    groups["training (sample)"] = ([known.texts[i] for i in sample], None)
    for name, texts in hp.UNKNOWN.items():
        groups[name] = (list(texts), None)
    best = {}
    print(f"| group | n | nearest similarity min / median / max | known at {understanding.KNOWN_SIMILARITY} | "
          "kind right | edit right | " + " | ".join(f"known at {t}" for t in THRESHOLDS) + " |")
    print("|---|---:|---|---:|---:|---:|" + "---:|" * len(THRESHOLDS))
    sims, misread = {}, []
    for name, (texts, kind) in groups.items():
        readings = editor.understand(texts)
        if name.startswith("held-out"):
            misread += [(r.text, r.asks) for r in readings if r.asks != asks[r.text]]
        s = np.array([r.similarity for r in readings])
        sims[name] = s
        right = f"{100 * np.mean([r.kind == kind for r in readings]):.0f}%" if kind else ""
        if name == "training (sample)":
            right = f"{100 * np.mean([r.kind == known.kinds[i] for r, i in zip(readings, sample)]):.0f}%"
        asked = f"{100 * np.mean([r.asks == asks[r.text] for r in readings]):.0f}%" if right else ""
        print(f"| {name} | {len(texts)} | {s.min():.2f} / {np.median(s):.2f} / {s.max():.2f} | "
              f"{100 * (s >= understanding.KNOWN_SIMILARITY).mean():.0f}% | {right} | {asked} | "
              + " | ".join(f"{100 * (s >= t).mean():.0f}%" for t in THRESHOLDS) + " |")
    held = np.concatenate([v for k, v in sims.items() if k.startswith("held-out")])
    unknown = np.concatenate([sims[k] for k in hp.UNKNOWN])
    for t in np.arange(0.40, 0.80, 0.01):
        best[round(float(t), 2)] = 0.5 * ((held >= t).mean() + (unknown < t).mean())
    threshold = max(best, key=best.get)
    print(f"\nbest threshold (balanced accuracy, held-out known vs unknown text): {threshold:.2f} "
          f"({100 * best[threshold]:.1f}%: held-out known {100 * (held >= threshold).mean():.0f}%, unknown "
          f"refused {100 * (unknown < threshold).mean():.0f}%)")
    for group, texts in hp.UNKNOWN.items():
        passed = [t for t, s in zip(texts, sims[group]) if s >= understanding.KNOWN_SIMILARITY]
        if passed:
            print(f"{group} read as known at {understanding.KNOWN_SIMILARITY}: {passed}")
    missed = [t for g, texts in hp.heldout().items()
              for t, s in zip(texts, sims[f"held-out {g}"]) if s < understanding.KNOWN_SIMILARITY]
    print(f"held-out phrasings not known at {understanding.KNOWN_SIMILARITY}: {missed}")
    print(f"held-out phrasings read as asking for another edit (text, read as): {misread}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
