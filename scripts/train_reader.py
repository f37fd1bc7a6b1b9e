"""Train the instruction reader: the text encoder's last layers fine-tuned to tell edits apart.

    python scripts/train_reader.py [--steps 900] [--out refit_addon/weights/instruction_reader.safetensors]

Trains on every instruction in ``weights/known_instructions.safetensors`` (written by
``scripts/export_instructions.py``) and every wording of ``training/reader_wording.py``, each
labelled with its edit (``training/reader.py``), on the CPU: about 10 minutes on 2 cores.
Prints how often it reads a sample of those instructions, the development phrasings (what a
recipe is chosen on) and the held-out ones
(``training/heldout_phrasings.py``, the test) as their edit, beside the nearest known
instruction's edit; writes the reader fp16 with its recipe and those figures.
"""

from __future__ import annotations

import argparse
import random
import sys
from dataclasses import asdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.reader import READER_PATH  # noqa: E402
from refit_addon.training.reader import ReaderTraining  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = ReaderTraining()
    parser.add_argument("--steps", type=int, default=defaults.steps)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=READER_PATH)
    args = parser.parse_args(argv)
    import torch

    from refit_addon.core.reader import save_reader
    from refit_addon.core.text import TextEncoder
    from refit_addon.core.understanding import KnownInstructions
    from refit_addon.training import heldout_phrasings
    from refit_addon.training.reader import nearest_accuracy, reading_accuracy, train_reader
    from refit_addon.training.reader_wording import reader_wordings

    torch.set_num_threads(args.threads)
    cfg = ReaderTraining(steps=args.steps)
    known, text = KnownInstructions.load(), TextEncoder()
    encoder = text.load()
    wordings = reader_wordings()
    reader = train_reader(encoder, known.texts + list(wordings),
                          list(zip(known.kinds, known.asks)) + list(wordings.values()), cfg)
    sample = dict(random.Random(0).sample(sorted(zip(known.texts, zip(known.kinds, known.asks))), 2000))
    figures = {}
    for name, asked in (("training sample", sample), ("development phrasings", heldout_phrasings.dev_edits()),
                        ("held-out phrasings", heldout_phrasings.edits())):
        figures[name] = {"reader": round(reading_accuracy(reader, encoder, asked), 4),
                         "nearest known": round(nearest_accuracy(known, text, asked), 4), "n": len(asked)}
        print(f"{name} ({len(asked)}): read as their edit {figures[name]['reader']:.1%}; the nearest known "
              f"instruction's edit {figures[name]['nearest known']:.1%}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    save_reader(tmp, reader, {"training": asdict(cfg), "read_right": figures})
    tmp.chmod(0o644)
    tmp.replace(args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
