"""Editing speed, load time and memory on this machine, beside the paper's real-time claim.

    python scripts/benchmark.py --weights refit_addon/weights/refit_editor.safetensors [--out bench.md]

The clip: a 300-frame procedural walk at 30 fps (``procedural.walk_keypoints``) with one edit
over all of it, i.e. 100 edited frames at the model's 10 fps. Two instructions: a style,
which the engine guides at 3 on the upper body and 1 on the legs (both branches, as a pose
edit), and a pose edit, guided at 3. Every
measurement runs in a fresh subprocess, for each instruction and sampler (ddpm: 100 steps per
window, the engine's default; ddim: 10, the add-on's) at 1 and 2 torch threads:

- load: ``Editor(weights)`` plus the text encoder's model;
- edit: the second of two identical edits (the first warms torch up); frames/s = 100 / s;
- peak memory: ``ru_maxrss`` after the first edit minus before it in the same process
  (torch allocates outside Python's heap, so tracemalloc would not see it), and the
  process's peak, load included;
- pose fit: the edited 300 frames fitted on the ReFit body from the source's bones
  (``posefit.fit_edit``, feet held above the source's floor), as the add-on does after every
  edit; "frames/s with pose fit" = 100 / (edit + fit).

On cores another job keeps busy, 2 threads can be many times slower than 1 (measured: 55x
for ddpm beside a training run), so that row takes minutes; that is the finding, not a bug.

The figures depend on the machine as much as on the code: the same code on the same kind of
2-core machine gave 56.9 ddpm frames/s one day and 13.4 another. So the table is headed by
two reference figures of the machine itself, a pure-Python loop (what the many small torch
calls of a 16-frame window cost) and a one-thread 512x512 matmul; compare runs by them, and
compare code against a baseline in the same run.

The paper's figure (appendix Table A4, one RTX 3090, 16-frame windows): 0.474 s sampling
+ 0.046 s coordinator + 0.126 s SMPL-X fit per window = 24.76 frames/s.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core.engine import EDITOR_PATH  # noqa: E402
from refit_addon.core.options import SAMPLERS  # noqa: E402

FRAMES, FPS = 300, 30.0
INSTRUCTIONS = ("walk like an old man", "raise the right hand higher")   # guided at 1 and at 3
PAPER_WINDOW_S = {"sampling": 0.474, "coordinator": 0.046, "fit": 0.126}   # per 16-frame window
PAPER_FPS = 24.76                                                          # 16 / their sum
GOALS = {"ddpm": 25.0, "ddim": 100.0}   # edited frames/s: the engine's default (the paper's DDPM), the fast one (the add-on's default)
PEAK_GOAL_MIB, LOAD_GOAL_S = 2048, 10.0


def _rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024   # Linux: KiB


def machine_reference() -> str:
    """How fast this machine is at what an edit spends its time on (see the docstring)."""
    import torch

    start = time.perf_counter()
    total = 0
    for i in range(10**7):
        total += i
    loop_s = time.perf_counter() - start
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    a = torch.randn(512, 512)
    a @ a
    start = time.perf_counter()
    for _ in range(100):
        a @ a
    gflops = 100 * 2 * 512**3 / (time.perf_counter() - start) / 1e9
    torch.set_num_threads(threads)
    return (f"This machine: a Python loop of 10^7 additions takes {loop_s:.2f} s; a 512x512 float32 matmul "
            f"runs at {gflops:.0f} GFLOP/s on one thread.")


def measure(weights: Path, sampler: str, threads: int, instruction: str) -> dict:
    """One measurement (see the module docstring); run in a fresh process."""
    import torch

    from refit_addon.core.canonical import resample
    from refit_addon.core.engine import MODEL_FPS, Editor
    from refit_addon.core.feet import ground_height
    from refit_addon.core.posefit import fit_edit
    from refit_addon.core.procedural import walk
    from refit_addon.core.rigmaps import refit_keypoint_rig
    from refit_addon.core.skeleton import forward_kinematics, refit_body

    torch.set_num_threads(threads)
    rig, skeleton = refit_keypoint_rig(), refit_body()
    world, heads = forward_kinematics(skeleton, *walk(FRAMES, FPS))     # the ReFit body's rest rotations are identity
    joints = rig.keypoints_from_world(world, heads, skeleton.names)
    edits = [(0, FRAMES - 1, instruction)]
    start = time.perf_counter()
    editor = Editor(weights)
    model_s = time.perf_counter() - start
    editor.text.load()
    load_s = time.perf_counter() - start
    before = _rss_mib()
    start = time.perf_counter()
    editor.edit(joints, FPS, edits, sampler=sampler)
    first_s = time.perf_counter() - start
    peak = _rss_mib()
    start = time.perf_counter()
    edited = editor.edit_motion(joints, FPS, edits, sampler=sampler)
    edit_s = time.perf_counter() - start
    start = time.perf_counter()
    fit_edit(rig, world, heads[:, 0], edited.unfaded, edited.moves, edited.weight, floor=ground_height(joints))
    fit_s = time.perf_counter() - start
    return {"sampler": sampler, "threads": threads, "instruction": instruction, "frames10": len(resample(joints, FPS, MODEL_FPS)),
            "load_s": load_s, "model_load_s": model_s, "first_edit_s": first_s, "edit_s": edit_s, "fit_s": fit_s,
            "edit_peak_mib": peak - before, "process_peak_mib": _rss_mib()}


def table(rows: list[dict], frames10: int) -> str:
    lines = ["| Instruction | Sampler | Threads | Load s (model + text) | First edit s | Edit s | Frames/s | Frames/s with pose fit | "
             "Pose fit s | Edit peak MiB | Process peak MiB |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['instruction']} | {r['sampler']} ({SAMPLERS[r['sampler']]} steps) | {r['threads']} | {r['load_s']:.1f} "
                     f"({r['model_load_s']:.1f} + {r['load_s'] - r['model_load_s']:.1f}) | "
                     f"{r['first_edit_s']:.2f} | {r['edit_s']:.2f} | {frames10 / r['edit_s']:.1f} | "
                     f"{frames10 / (r['edit_s'] + r['fit_s']):.1f} | {r['fit_s']:.2f} | "
                     f"{r['edit_peak_mib']:.0f} | {r['process_peak_mib']:.0f} |")
    sample_s = PAPER_WINDOW_S["sampling"] + PAPER_WINDOW_S["coordinator"]
    lines.append(f"| paper: RTX 3090 (Table A4) | — | — | — | — | {sample_s:.3f} / 16 frames | {16 / sample_s:.1f} | "
                 f"{PAPER_FPS} | {PAPER_WINDOW_S['fit']} / 16 frames | — | — |")
    verdicts = []
    for sampler, goal in GOALS.items():
        for instruction in dict.fromkeys(r["instruction"] for r in rows):
            mine = [frames10 / r["edit_s"] for r in rows if r["sampler"] == sampler and r["instruction"] == instruction]
            if mine:   # the best thread count
                verdicts.append(f"{sampler}, '{instruction}': {max(mine):.1f} frames/s (goal >= {goal:g}) "
                                f"{'met' if max(mine) >= goal else 'NOT met'}")
    peak, load = max(r["process_peak_mib"] for r in rows), min(r["load_s"] for r in rows)
    verdicts.append(f"peak {peak:.0f} MiB (goal <= {PEAK_GOAL_MIB}) {'met' if peak <= PEAK_GOAL_MIB else 'NOT met'}")
    verdicts.append(f"load {load:.1f} s (goal <= {LOAD_GOAL_S:g}) {'met' if load <= LOAD_GOAL_S else 'NOT met'}")
    return "\n".join(lines) + "\n\nGoals: " + "; ".join(verdicts) + ".\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--sampler", nargs="+", default=list(SAMPLERS), choices=list(SAMPLERS))
    ap.add_argument("--instruction", nargs="+", default=list(INSTRUCTIONS), help="one edit each, over the clip")
    ap.add_argument("--out", type=Path, default=None, help="also write the table here (markdown)")
    ap.add_argument("--child", nargs=3, metavar=("SAMPLER", "THREADS", "INSTRUCTION"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.weights, args.child[0], int(args.child[1]), args.child[2])))
        return 0

    reference = machine_reference()
    print(reference, flush=True)
    rows = []
    for instruction in args.instruction:
        for threads in args.threads:
            for sampler in args.sampler:
                proc = subprocess.run([sys.executable, __file__, "--weights", str(args.weights), "--child", sampler,
                                       str(threads), instruction], capture_output=True, text=True)
                if proc.returncode:
                    raise SystemExit(f"the {sampler} / {threads}-thread measurement failed:\n{proc.stderr[-3000:]}")
                rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
                print(f"  '{instruction}', {sampler}, {threads} thread(s): {rows[-1]['edit_s']:.2f} s", flush=True)
    frames10 = rows[0]["frames10"]
    text = (f"{reference}\n\nCheckpoint {args.weights}; {FRAMES}-frame walk at {FPS:g} fps, one edit over the "
            f"whole clip = {frames10} edited frames at 10 fps.\n\n" + table(rows, frames10))
    print("\n" + text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
