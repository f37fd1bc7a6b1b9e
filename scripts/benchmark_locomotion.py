"""Locomotion edits that change where the character goes, on the procedural walk (300 frames, 30 fps):

    python scripts/benchmark_locomotion.py [--sampler ddim]

- In place: the walk with its root travel taken out (a cycle on the spot), "walk faster" on
  every frame, with ``allow_travel`` on and off: how far the root ends from where it started,
  and how far it ever gets from its mean.
- Ending mid-clip: "walk like an old man" on frames 60-140, rejoining the path and with
  ``continue_path``: the root's top horizontal speed over frames 120-160 (the source's
  beside it) and the offset the rest of the clip is carried by.

Engine keypoints only (no rig); the rig-space figures are ``benchmark_rigspace.py --continue-path``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sampler", default="ddim")
    args = ap.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from refit_addon.core import engine, procedural
    from refit_addon.core.options import EditOptions

    editor = engine.default_editor()
    walk = procedural.walk_keypoints(300).astype(np.float64)
    cycle = walk.copy()
    cycle[..., :2] -= walk[:, :1, :2] - walk[:1, :1, :2]
    print(f"in place: the cycle {engine.in_place(cycle)}, the walk {engine.in_place(walk)}")
    for travel in (True, False):
        m = editor.edit_motion(cycle.astype(np.float32), 30.0, [(0, 299, "walk faster")],
                               EditOptions(sampler=args.sampler, allow_travel=travel))
        xy = m.joints[:, 0, :2]
        print(f"'walk faster' on the cycle, allow_travel {travel!s:5}: root ends {np.linalg.norm(xy[-1] - xy[0]):.2f} m "
              f"from its start, at most {np.linalg.norm(xy - xy.mean(0), axis=1).max():.2f} m from its mean")

    def top_speed(j):
        return float(np.linalg.norm(np.diff(j[120:161, 0, :2], axis=0), axis=1).max() * 30.0)

    for carry in (False, True):
        m = editor.edit_motion(walk.astype(np.float32), 30.0, [(60, 140, "walk like an old man")],
                               EditOptions(sampler=args.sampler, continue_path=carry))
        print(f"'walk like an old man' 60-140, continue_path {carry!s:5}: root top speed over frames 120-160 "
              f"{top_speed(m.joints):.2f} m/s (source {top_speed(walk):.2f}), rest carried "
              f"{np.linalg.norm(m.shift[-1]):.2f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
