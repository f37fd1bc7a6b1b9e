"""End-to-end edit time in Blender: read, engine, pose fit, write, as an animator waits for it.

The demo character (skinned) walks for 300 and for 3,000 frames at 30 fps; one instruction
over frames 10..N-10 runs through ``api.edit_action`` with the add-on's default sampler and one
torch thread. Each measurement runs in a fresh process on the bpy module: a first edit warms
torch and loads the model, the second is timed (its read / engine / fit / write split
comes from ``EditResult.timings``).

    python scripts/benchmark_blender.py [--frames 300 3000] [--repeats 2] [--baseline PATH]

``--baseline PATH``: another checkout (e.g. ``git worktree add /tmp/base <commit>``) measured
alternately with this one in the same run, so the two are compared on the same machine state.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
INSTRUCTION = "raise the right hand higher"


def measure(repo: Path, frames: int) -> dict:
    sys.path.insert(0, str(repo))
    import torch

    torch.set_num_threads(1)
    import bpy

    from refit_addon import api
    from refit_addon.blender import character

    bpy.ops.wm.read_homefile(use_empty=True)
    obj = character.build_refit_character("ReFit")
    character.apply_walk(obj, frames)
    source = obj.animation_data.action
    edits = [(10, frames - 10, INSTRUCTION)]
    api.edit_action(obj, edits, action=source)                     # warm: model load, first torch calls
    start = time.perf_counter()
    result = api.edit_action(obj, edits, action=source)
    total = time.perf_counter() - start
    return {"frames": frames, "total_s": total, **{k: float(v) for k, v in result.timings.items()}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, nargs="+", default=[300, 3000])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--baseline", type=Path, help="another checkout, measured alternately")
    ap.add_argument("--child", nargs=2, metavar=("REPO", "FRAMES"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure(Path(args.child[0]), int(args.child[1]))))
        return 0
    repos = [("this", ROOT)] + ([("baseline", args.baseline.resolve())] if args.baseline else [])
    rows = []
    for frames in args.frames:
        for _ in range(args.repeats):
            for name, repo in repos:
                proc = subprocess.run([sys.executable, __file__, "--child", str(repo), str(frames)],
                                      capture_output=True, text=True)
                if proc.returncode:
                    raise SystemExit(f"{name} at {frames} frames failed:\n{proc.stderr[-3000:]}")
                row = {"code": name, **json.loads(proc.stdout.strip().splitlines()[-1])}
                rows.append(row)
                print(f"{name:<9} {frames:5d} frames: total {row['total_s']:.2f} s (read {row.get('read_s', 0):.2f}, "
                      f"engine {row.get('engine_s', 0):.2f}, fit {row.get('fit_s', 0):.2f}, "
                      f"write {row.get('write_s', 0):.2f})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
