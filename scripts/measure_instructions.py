"""What the sentence encoder makes of new training instructions, before training on them.

    python scripts/measure_instructions.py [--cache ../cache/refit_data] [--known FILE]

Every instruction the templates (``training/instructions.py``) give a prepared cache that a
known-instructions table (default: the shipped ``known_instructions.safetensors``, the
instructions the shipped model was trained on) does not hold is a new one. For each, its
nearest known instruction (all-MiniLM-L6-v2 cosine) and whether that one asks for the same
edit: the same target style, the same donor action, the same adjustment the same way, or
keep. An edit model follows the sentence vector, so a new phrasing whose nearest known one
asks for another edit is one the shipped model gets wrong, and one training on it can teach.
Printed per case, worst first.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.understanding import KNOWN_PATH, KnownInstructions  # noqa: E402


def edit_labels(cache_dir: Path) -> dict[str, set[str]]:
    """Every instruction of the templates -> the edits it asks for ("style old", "fine
    arm_raise +", "part wave", "keep"), mirror images included (a mirror asks for the same edit
    on the other side, which the label leaves out)."""
    from refit_addon.core.text import mirror_text
    from refit_addon.training import instructions
    from refit_addon.training.motion_cache import MotionCache, instruction_cases

    cache = MotionCache.load(cache_dir)
    labels: dict[str, set[str]] = defaultdict(set)
    for case in instruction_cases(cache.clips, cache.pairs, cache.segments):
        task, *args = case
        if task == "style":
            label = f"style {instructions.style_key(args[1])}"
        elif task == "part":
            label = f"part {args[0]}"
        elif task == "fine":
            kind, amount = args[0], args[1]
            label = f"fine {kind} {'+' if instructions.direction_of(kind, amount) > 0 else '-'}"
        else:
            label = "keep"
        for text in instructions.instructions_for(case):
            labels[text].add(label)
            labels[mirror_text(text)].add(label)
    return labels


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT.parent / "cache" / "refit_data")
    ap.add_argument("--known", type=Path, default=KNOWN_PATH, help="the instructions a model was trained on")
    ap.add_argument("--examples", type=int, default=3, help="misread phrasings printed per case")
    args = ap.parse_args(argv)
    import torch

    from refit_addon.core.text import TextEncoder

    torch.set_num_threads(2)
    labels = edit_labels(args.cache)
    known = KnownInstructions.load(args.known)
    texts = set(known.texts)
    new = [t for t in labels if t not in texts]
    missing = [t for t in known.texts if t not in labels]
    print(f"{len(labels)} instructions from the templates; {len(known.texts)} known ({args.known.name}), "
          f"{len(new)} new, {len(missing)} known ones the templates no longer give")
    if not new:
        return 0
    vectors = TextEncoder(cache_path=args.cache / "text_embeddings.npz").encode(new)   # the trainer's
    index, similarity = known.nearest(vectors, 1)
    by_case: dict[str, list[tuple[str, str, float, bool]]] = defaultdict(list)
    for text, i, s in zip(new, index[:, 0], similarity[:, 0]):
        near = known.texts[int(i)]
        right = bool(labels[text] & labels.get(near, set()))
        for label in labels[text]:
            by_case[label].append((text, near, float(s), right))
    rows = sorted(by_case.items(), key=lambda kv: np.mean([r[3] for r in kv[1]]))
    print("\n| edit | new phrasings | nearest known asks for the same edit | nearest similarity median |")
    print("|---|---:|---:|---:|")
    for label, found in rows:
        print(f"| {label} | {len(found)} | {100 * np.mean([r[3] for r in found]):.0f}% | "
              f"{np.median([r[2] for r in found]):.2f} |")
    everything = [r for found in by_case.values() for r in found]
    print(f"| all | {len(new)} | {100 * np.mean([r[3] for r in everything]):.0f}% | "
          f"{np.median([r[2] for r in everything]):.2f} |")
    print("\nNew phrasings whose nearest known instruction asks for another edit:")
    for label, found in rows:
        wrong = [r for r in found if not r[3]][: args.examples]
        for text, near, s, _ in wrong:
            print(f"- {label}: '{text}' -> '{near}' ({s:.2f}, {', '.join(sorted(labels.get(near, {'?'})))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
