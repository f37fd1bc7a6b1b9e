"""Evaluate an editing checkpoint on held-out triplets: the appendix's Table A1, per task.

    python scripts/evaluate.py --cache cache/refit_data --weights refit_addon/weights/refit_editor.safetensors \\
        --split test --n 20 --out eval/

Triplets: ``evaluation.evaluation_triplets`` (style, body part, fine-grained per adjustment
kind, and "keep" = an instruction to change nothing), n of each, seeded. Each is edited
over the frames its target changes (``metrics.edit_range``) with its instruction. Rows:
the ground truth ("Target", the table's "Real Data"), the source unchanged, the inpainting
baseline of appendix C.2 on the same network (``inpainting``), and ReFit with each sampler
(``--parts-free`` and ``--no-coordinator`` add ablations, each paired with its full row).
Metrics are ``metrics.score``'s (see refit_addon/training/metrics.py), and for the ReFit
rows the same measures on the bones (``core/rigspace.py``): each edit fitted onto the ReFit
body from its source's bones (``posefit.fit_edit``, as the add-on does); the embedding for
retrieval and FID is the retrieval encoder (scripts/train_retrieval.py). Writes eval.md
(tables) and eval.json (numbers, per-kind success, run times) to --out and prints the tables.

``--phrasings`` adds the held-out-phrasing tables of ``scripts/evaluate_phrasings.py`` (styles
reached by the style measure, adjustments' and body-part actions' success, training wordings
against phrasings training never saw), to eval.md and eval.json.

Run time of the default run (n=20: 240 triplets, ~11k frames at 10 fps; the shipped 3.59M-parameter
wide model, one torch thread on 2 CPU cores shared with other work, 2026-12-25): ReFit ddpm
about 510 s (100 steps per window), ReFit ddim and inpainting ddim 50-100 s each, embedding
and scoring a few seconds. ``--sampler ddim`` skips the slow row.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from refit_addon.core import keypoints as kp  # noqa: E402
from refit_addon.core.engine import EDITOR_PATH, MODEL_FPS, Editor  # noqa: E402
from refit_addon.core.options import SAMPLERS  # noqa: E402
from refit_addon.core.feet import ground_height  # noqa: E402
from refit_addon.core.posefit import fit_edit, fit_pose, load_initializer  # noqa: E402
from refit_addon.core.rigmaps import refit_keypoint_rig  # noqa: E402
from refit_addon.core.rigspace import keypoint_rig_report  # noqa: E402
from refit_addon.training.evaluation import evaluation_triplets  # noqa: E402
from refit_addon.training.inpainting import inpaint  # noqa: E402
from refit_addon.training.metrics import edit_range, paired_difference, score  # noqa: E402
from refit_addon.training.motion_cache import MotionCache  # noqa: E402
from refit_addon.training.retrieval import ENCODER_PATH, MotionEmbedder  # noqa: E402

TASKS = {"style": "Style transfer", "body_part": "Body part replacement", "fine": "Fine-grained adjustment",
         "keep": "Keep (identity instruction)"}
COLUMNS = [  # (header, key path into metrics.score's dict, format, scale)
    ("FID↓", ("fid",), "{:.3f}", 1), ("Div→", ("diversity",), "{:.3f}", 1),
    ("Edit cm↓", ("edit_cm",), "{:.2f}", 1), ("Pose cm↓", ("pose_cm",), "{:.2f}", 1),
    ("Keep cm↓", ("keep_cm",), "{:.2f}", 1),
    ("Success %↑", ("success",), "{:.1f}", 1), ("Skate %↓", ("skate",), "{:.1f}", 100),
    ("Jitter→1", ("jitter",), "{:.2f}", 1),
    *[(f"{d} {k}", (d, k), "{:.2f}" if k == "AvgR" else "{:.1f}", 1)
      for d in ("E2S", "E2T") for k in ("R@1", "R@2", "R@3", "AvgR")],
]


SOURCE = "Source unchanged"


def methods(editor: Editor, samplers: list[str], inpaint_sampler: str | None, guidance: float,
            parts_free: bool = False, no_coordinator: bool = False) -> dict:
    """Method name -> fn(triplet, edits, seed) -> edited (T, 28, 3) at 10 fps."""
    rows = {"Target (real data)": lambda t, edits, seed: t.target, SOURCE: lambda t, edits, seed: t.source}
    if inpaint_sampler:
        rows[f"Inpainting ({inpaint_sampler})"] = lambda t, edits, seed: inpaint(
            editor, t.source, MODEL_FPS, edits, t.mask, seed=seed, sampler=inpaint_sampler, guidance=guidance)
    for s in samplers:
        for hold in (True, False) if parts_free else (True,):
            name = f"ReFit ({s})" if hold else f"ReFit ({s}, parts free)"
            rows[name] = lambda t, edits, seed, s=s, hold=hold: editor.edit_motion(
                t.source, MODEL_FPS, edits, seed=seed, sampler=s, guidance=guidance, keep_other_parts=hold)
    if no_coordinator:   # the ablation of appendix C.4: the same networks, no push in the last 20 DDPM steps
        ablated = copy.copy(editor)
        ablated.coordinator = None
        rows["ReFit (ddpm, no coordinator)"] = lambda t, edits, seed: ablated.edit_motion(
            t.source, MODEL_FPS, edits, seed=seed, sampler="ddpm", guidance=guidance)
    return rows


def run(fn, triplets, name: str) -> tuple[list, float]:
    """Each triplet's edit: keypoints (T, 28, 3), or the engine's EditedMotion for ReFit rows."""
    start = last_report = time.perf_counter()
    out = []
    for i, t in enumerate(triplets):
        first, last = edit_range(t)
        edited = fn(t, [(first, last, t.text)], i)
        out.append(edited if hasattr(edited, "unfaded") else np.asarray(edited, np.float64))
        if time.perf_counter() - last_report > 60:
            last_report = time.perf_counter()
            print(f"  {name}: {i + 1}/{len(triplets)} in {last_report - start:.0f} s", flush=True)
    return out, time.perf_counter() - start


class SourceBones:
    """Each triplet's source on the ReFit body's bones (fitted once), for the rig-space rows."""

    def __init__(self, triplets):
        self.rig, self.initializer, self.triplets, self.fits = refit_keypoint_rig(), load_initializer(), triplets, {}

    def __getitem__(self, i):
        if i not in self.fits:
            self.fits[i] = fit_pose(self.rig, self.triplets[i].source, initializer=self.initializer)
        return self.fits[i]


def rig_space(triplets, ids, motions, sources: SourceBones) -> dict:
    """Rig-space measures of ReFit edits (core/rigspace.py) over one task's triplets: the
    edits fitted onto the ReFit body from the source's bones, as the add-on does."""
    reports = []
    for i in ids:
        t, m, src = triplets[i], motions[i], sources[i]
        deltas, root, _ = fit_edit(sources.rig, src.deltas, src.root, m.unfaded, m.moves, m.weight,
                                   floor=ground_height(t.source))
        kept = np.asarray(m.moves)[:, [kp.KEYPOINT_INDEX[n] for n in sources.rig.joint_names]] == 0
        result = sources.rig.keypoints_from_deltas(torch.from_numpy(deltas), torch.from_numpy(root)).numpy()
        reports.append(keypoint_rig_report(sources.rig, src.deltas, deltas, kept, np.asarray(m.weight) > 0,
                                           src.keypoints, result, MODEL_FPS))
    return {"kept_max_deg": max(r.kept_max_deg for r in reports),
            "twist_max_deg": float(np.mean([r.twist_max_deg for r in reports])),
            "flips": int(sum(r.flips for r in reports)),
            "sliding_source": float(np.mean([r.sliding_source for r in reports])),
            "sliding_result": float(np.mean([r.sliding_result for r in reports]))}


def rig_table(rig_rows: dict, counts: dict) -> str:
    lines = ["### In the bones (ReFit rows fitted onto the ReFit body from the source's bones)", "",
             "| Task | Method | Kept bones, max ° | Twist of edited bones, ° (mean of per-triplet max) | Flips | "
             "Foot sliding %: source -> result |", "|---|---|---:|---:|---:|---:|"]
    for task in counts:
        for method, per_task in rig_rows.items():
            r = per_task[task]
            lines.append(f"| {TASKS[task]} | {method} | {r['kept_max_deg']:.2f} | {r['twist_max_deg']:.1f} | "
                         f"{r['flips']} | {100 * r['sliding_source']:.1f} -> {100 * r['sliding_result']:.1f} |")
    return "\n".join(lines) + "\n"


def _cell(result: dict, path: tuple, fmt: str, scale: float) -> str:
    for key in path:
        result = result[key]
    return fmt.format(result * scale) if np.isfinite(result) else "—"


def _differences(results: dict, task: str, measure: str = "edit") -> str:
    """One line: each edited row's Edit (or Pose, or Keep) cm minus the baselines' and, for an
    ablation ("parts free", "no coordinator"), minus its full row, per triplet, mean ± s.e.;
    "" when Keep does not apply (every joint may move)."""
    each = {m: per_task[task][f"{measure}_cm_each"] for m, per_task in results.items()}
    inpainting = [m for m in each if m.startswith("Inpainting")]
    refit = [m for m in each if m.startswith("ReFit")]
    pairs = [(m, SOURCE) for m in inpainting + refit] + [(m, b) for m in refit for b in inpainting]
    full = {m: m.split(",")[0] + ")" for m in refit if "," in m}          # "ReFit (ddpm, x)" -> "ReFit (ddpm)"
    pairs += [(m, b) for m, b in full.items() if b in each]
    cells = []
    for m, b in pairs:
        mean, se = paired_difference(each[m], each[b])
        if np.isfinite(mean):
            cells.append(f"{m} − {b}: {mean:+.2f} ± {se:.2f}")
    if measure == "keep" and not cells:
        return ""
    return (f"{measure.capitalize()} cm difference per triplet (mean ± standard error): "
            + ("; ".join(cells) if cells else "—") + ".")


def tables(results: dict, timing: dict, triplet_counts: dict, batch: int) -> str:
    lines = []
    for task, title in TASKS.items():
        if task not in triplet_counts:
            continue
        n = triplet_counts[task]
        lines += [f"### {title} ({n} triplets; retrieval in batches of {min(batch, n)})", "",
                  "| Method | " + " | ".join(c[0] for c in COLUMNS) + " |",
                  "|---|" + "---:|" * len(COLUMNS)]
        for method, per_task in results.items():
            lines.append(f"| {method} | " + " | ".join(_cell(per_task[task], *c[1:]) for c in COLUMNS) + " |")
        lines += ["", _differences(results, task), "", _differences(results, task, "pose"), ""]
        keep = _differences(results, task, "keep")
        lines += [keep, ""] if keep else []
    kinds = sorted({k for per_task in results.values() for k in per_task.get("fine", {}).get("success_by_kind", {})})
    if kinds:
        lines += ["### Fine-grained success rate by adjustment kind (%)", "",
                  "| Method | " + " | ".join(kinds) + " |", "|---|" + "---:|" * len(kinds)]
        for method, per_task in results.items():
            by_kind = per_task["fine"]["success_by_kind"]
            lines.append(f"| {method} | " + " | ".join(f"{by_kind[k]:.0f}" for k in kinds) + " |")
        lines.append("")
    lines += ["### Run time", "", "| Method | seconds | s / triplet |", "|---|---:|---:|"]
    total = sum(triplet_counts.values())
    lines += [f"| {m} | {s:.1f} | {s / total:.3f} |" for m, s in timing.items()]
    return "\n".join(lines) + "\n"


def held_out_phrasings(cache: MotionCache, editor: Editor, weights: Path, split: str, seed: int,
                       *extra: str) -> tuple[list[str], dict]:
    """``scripts/evaluate_phrasings.py``'s tables with its defaults (``extra``: more of its
    options) on ``editor`` (loaded from ``weights``): held-out phrasings beside training ones, DDIM."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate_phrasings", ROOT / "scripts" / "evaluate_phrasings.py")
    phrasing = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(phrasing)
    args = phrasing.options(["--weights", str(weights), "--split", split, "--seed", str(seed), *extra])
    return phrasing.phrasing_tables(cache, editor, args)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=ROOT / "cache" / "refit_data", help="prepare_data.py output")
    ap.add_argument("--weights", type=Path, default=EDITOR_PATH, help="editing checkpoint")
    ap.add_argument("--retrieval", type=Path, default=ENCODER_PATH, help="retrieval encoder")
    ap.add_argument("--split", default="test", choices=("test", "val"))
    ap.add_argument("--n", type=int, default=20, help="triplets per task (per adjustment kind for fine)")
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument("--sampler", nargs="+", default=list(SAMPLERS), choices=list(SAMPLERS),
                    help="ReFit rows (ddpm: 100 steps per window, the slow one)")
    ap.add_argument("--inpaint-sampler", default="ddim", choices=[*SAMPLERS, "none"],
                    help="sampler of the inpainting baseline ('none' leaves it out)")
    ap.add_argument("--parts-free", action="store_true",
                    help="also a ReFit row per sampler without the part hold (keep_other_parts=False)")
    ap.add_argument("--no-coordinator", action="store_true",
                    help="also a ReFit ddpm row without the body-part coordinator (the only sampler it guides)")
    ap.add_argument("--guidance", type=float, default=3.0)
    ap.add_argument("--batch", type=int, default=32, help="retrieval batch size")
    ap.add_argument("--seed", type=int, default=0, help="triplets and retrieval shuffle")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--phrasings", action="store_true",
                    help="also held-out phrasings against training ones (scripts/evaluate_phrasings.py's tables: "
                         "styles, adjustments, body parts; about 6 minutes on one thread)")
    ap.add_argument("--out", type=Path, required=True, help="folder for eval.md and eval.json")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    cache = MotionCache.load(args.cache)
    triplets = [t for t in evaluation_triplets(cache, args.split, args.n, args.seed) if t.task in args.tasks]
    by_task = {task: [i for i, t in enumerate(triplets) if t.task == task] for task in TASKS if task in args.tasks}
    counts = {task: len(ids) for task, ids in by_task.items()}
    print(f"{len(triplets)} {args.split} triplets: {counts}", flush=True)

    editor = Editor(args.weights)
    steps = editor.metadata.get("train_steps", "?")
    editor.text.encode(sorted({t.text for t in triplets}))   # outside the timings: the first encode loads the model
    embedder = MotionEmbedder.load(args.retrieval)
    fixed = {k: embedder.embed([getattr(t, k) for t in triplets]) for k in ("source", "target")}

    results, timing, rig_rows = {}, {}, {}
    sources = SourceBones(triplets)
    rows = methods(editor, args.sampler, None if args.inpaint_sampler == "none" else args.inpaint_sampler,
                   args.guidance, args.parts_free, args.no_coordinator)
    for name, fn in rows.items():
        motions, timing[name] = run(fn, triplets, name)
        edited = [np.asarray(m.joints, np.float64) if hasattr(m, "unfaded") else m for m in motions]
        if any(hasattr(m, "unfaded") for m in motions):
            rig_rows[name] = {task: rig_space(triplets, ids, motions, sources) for task, ids in by_task.items()}
        emb = embedder.embed(edited)
        results[name] = {task: score([triplets[i] for i in ids], [edited[i] for i in ids],
                                     {"edited": emb[ids], "source": fixed["source"][ids],
                                      "target": fixed["target"][ids]}, args.batch, args.seed)
                         for task, ids in by_task.items()}
        print(f"{name}: {timing[name]:.1f} s", flush=True)

    header = (f"Checkpoint {args.weights} (step {steps}), {args.split} split, n={args.n}, seed {args.seed}, "
              f"guidance {args.guidance}, {args.threads} torch thread(s). Edit / Keep cm: MPJPE to the target on "
              "the edited joints / on the others, edited frames; Pose cm: Edit with the pelvis's horizontal "
              "position removed from both each frame (where the body goes left out); Success: fine-grained change "
              ">= half the asked amount, asked way; Skate: foot-skating frames at 20 fps; Jitter: mean "
              "acceleration over the source's.\n\n")
    text = header + tables(results, timing, counts, args.batch) + "\n" + rig_table(rig_rows, counts)
    phrasings = {}
    if args.phrasings:
        lines, phrasings = held_out_phrasings(cache, editor, args.weights, args.split, args.seed)
        text += "\n" + "\n".join(lines)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "eval.md").write_text(text)
    (args.out / "eval.json").write_text(json.dumps(
        {"weights": str(args.weights), "train_steps": steps, "split": args.split, "n": args.n, "seed": args.seed,
         "guidance": args.guidance, "threads": args.threads, "counts": counts, "seconds": timing,
         "results": results, "rig_space": rig_rows, "phrasings": phrasings}, indent=1, default=float))
    print("\n" + text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
