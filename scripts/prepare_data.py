"""Build the training cache from the shared mocap (refit_addon.training.motion_cache).

Reads every clip once, retargets it onto the ReFit body at 10 fps, aligns the style pairs,
finds the MotionCutMix donors and kick peaks, lists all instructions, fits the
normalization stats on sampled training windows, and writes <out>/motion.npz + index.json.

    python scripts/prepare_data.py --data ../shared/data --out ../cache/refit_data --report

--report prints counts per split, dataset, content, style and task, and draws a few
evaluation triplets (source grey beside target in colour) into <out>/triplets.png.
--instructions-only lists the instructions of an existing cache anew from the templates
(``training/instructions.py``), leaving its motion, pairs and stats as they are: a template
change needs no new read of the mocap.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_addon.core.datasets import DATASETS, DEFAULT_DATA_DIR  # noqa: E402
from refit_addon.training.evaluation import evaluation_triplets  # noqa: E402
from refit_addon.training.motion_cache import MotionCache, all_instructions, build_cache  # noqa: E402
from refit_addon.training.report import plot_triplets, summary  # noqa: E402
from refit_addon.training.sampler import fit_normalization  # noqa: E402

#: Triplets drawn into the report's picture: (task, adjustment kind or None), in order.
PICTURE = (("style", None), ("style", None), ("body_part", None), ("body_part", None),
           ("fine", "arm_raise"), ("fine", "crouch"), ("fine", "lean"), ("fine", "head_turn"),
           ("fine", "stance"), ("fine", "speed"))


def report(cache: MotionCache, out: Path) -> None:
    print(summary(cache))
    triplets = evaluation_triplets(cache, "test", n=4, seed=1)
    picked = []
    for task, kind in PICTURE:
        for t in triplets:
            if t.task == task and (kind is None or t.adjustment.kind == kind) and all(t is not p for p in picked):
                picked.append(t)
                break
    plot_triplets(picked, out / "triplets.png")
    print(f"picture of {len(picked)} test triplets: {out / 'triplets.png'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=Path(DEFAULT_DATA_DIR), help="folder with the shared archives")
    ap.add_argument("--out", type=Path, required=True, help="cache folder to write")
    ap.add_argument("--datasets", nargs="+", default=list(DATASETS), choices=DATASETS)
    ap.add_argument("--stats-windows", type=int, default=20000, help="training windows the stats are fitted on")
    ap.add_argument("--report", action="store_true", help="print counts and draw triplets.png")
    ap.add_argument("--report-only", action="store_true", help="report on an existing cache, build nothing")
    ap.add_argument("--instructions-only", action="store_true",
                    help="list an existing cache's instructions anew from the templates, nothing else")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)  # many small tensors: extra threads only contend on a small machine

    if args.report_only:
        report(MotionCache.load(args.out), args.out)
        return 0
    if args.instructions_only:
        cache = MotionCache.load(args.out)
        before = len(cache.instructions)
        cache.instructions = all_instructions(cache.clips, cache.pairs, cache.segments)
        cache.save(args.out)
        print(f"{args.out}: {len(cache.instructions)} instructions (were {before})")
        return 0
    start = time.monotonic()
    cache = build_cache(args.data, args.datasets)
    cache.stats = fit_normalization(cache, args.stats_windows)
    cache.save(args.out)
    size = sum((args.out / name).stat().st_size for name in ("motion.npz", "index.json")) / 2 ** 20
    print(f"cache written to {args.out} ({size:.1f} MiB) in {time.monotonic() - start:.0f} s")
    if args.report:
        report(cache, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
