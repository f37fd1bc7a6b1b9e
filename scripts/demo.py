"""ReFit's main job on the bundled defaults: the demo character's walk, round-tripped.

Generates the ReFit body's procedural walk, turns it into the 28 keypoints, fits the body's
own rotations back with the shipped pose initializer + Adam, and prints how close the
fitted pose comes, with the time it took.

    python scripts/demo.py [--frames 300] [--out demo_out]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from refit_addon.core.posefit import fit_pose, load_initializer  # noqa: E402
from refit_addon.core.procedural import walk_keypoints  # noqa: E402
from refit_addon.core.rigmaps import refit_keypoint_rig  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300, help="walk length at 30 fps")
    ap.add_argument("--out", type=Path, default=Path("demo_out"))
    args = ap.parse_args(argv)
    torch.set_num_threads(2)

    source = walk_keypoints(args.frames, fps=30.0)
    fit = fit_pose(refit_keypoint_rig(), source, initializer=load_initializer())
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / "walk_fit.npz", source=source, fitted=fit.keypoints,
                        local_quaternions=fit.local_quaternions(), root=fit.root)
    print(f"ReFit demo: {args.frames}-frame procedural walk on the ReFit body, fitted back in "
          f"{fit.seconds:.2f} s: mean keypoint error {fit.error.mean() * 100:.2f} cm, "
          f"max {fit.error.max() * 100:.2f} cm -> {args.out / 'walk_fit.npz'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
