"""Edit armature animation from the command line, in Blender or on the bpy module.

Inside Blender (the .blend is opened by Blender itself):

    blender -b scene.blend --python scripts/refit_batch.py -- --object Armature \\
        --edit "20:60:raise the right hand higher" --edit "61:140:walk like an old man" --save out.blend

On the bpy module (``pip install bpy``):

    python scripts/refit_batch.py scene.blend --object Armature --edit "20:60:wave" --save out.blend
    python scripts/refit_batch.py --bvh in.bvh --edit "1:40:bow" --bvh-out out.bvh
    python scripts/refit_batch.py --jobs jobs.json

With no ``--edit`` the motion is re-fitted unchanged (a check of the rig map and the fit).
BVH files go through Blender's own importer and exporter. A jobs file is a JSON list of
objects with the same keys as the options (``blend``, ``object``, ``edits`` as
``[[first, last, text], ...]``, ``save``, ``bvh``, ``bvh_out``, ``seed``, ...); each job
starts from an empty scene (or its own .blend).

Prints one line per finished job (how each instruction was read, the edit's notes and
warnings), and for several jobs a summary (done, failed with reasons,
skipped, times); on any failure prints a one-line reason to stderr and exits non-zero (1: a
job failed, 2: bad arguments). With previews, one HTML page links every contact sheet.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import traceback
from dataclasses import dataclass, field, replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from refit_addon.core.options import ADDON_DEFAULTS, SAMPLERS, EditOptions  # noqa: E402  (plain Python: cheap before any job)


class JobError(Exception):
    """A job cannot run or failed: the message is the one line the user sees."""


class RayUnavailable(JobError):
    """--ray cannot start: Ray is missing or the cluster cannot be reached."""


@dataclass
class Job:
    blend: str | None = None
    object: str | None = None
    edits: list[tuple[int, int, str]] = field(default_factory=list)
    save: str | None = None
    bvh: str | None = None
    bvh_out: str | None = None
    bvh_scale: float = 0.01
    frame_range: tuple[int, int] | None = None
    options: EditOptions | None = None   # seed, sampler, guidance, foot_lock, keep_other_parts, continue_path
    preview: str | None = None
    overwrite_inputs: bool = False       # allow an output to replace one of the job's input files


def parse_edit(text: str) -> tuple[int, int, str]:
    """'20:60:raise the right hand' -> (20, 60, 'raise the right hand'); an empty text is kept (and refused later)."""
    parts = text.split(":", 2)
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--edit {text!r}: expected FIRST:LAST:INSTRUCTION")
    try:
        first, last = int(parts[0]), int(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(f"--edit {text!r}: FIRST and LAST must be frame numbers") from None
    if first > last:
        raise argparse.ArgumentTypeError(f"--edit {text!r}: FIRST ({first}) is after LAST ({last})")
    return first, last, parts[2]


def parse_range(text: str) -> tuple[int, int]:
    try:
        first, last = (int(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--frame-range {text!r}: expected FIRST:LAST") from None
    if first > last:
        raise argparse.ArgumentTypeError(f"--frame-range {text!r}: FIRST ({first}) is after LAST ({last})")
    return first, last


def parse_shard(text: str) -> tuple[int, int]:
    """'2/8' -> (2, 8): the second of eight slices."""
    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard {text!r}: expected K/N, e.g. 2/8") from None
    if not 1 <= k <= n:
        raise argparse.ArgumentTypeError(f"--shard {text!r}: K must be from 1 to N")
    return k, n


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="refit_batch", description="Edit armature animation from text instructions.")
    p.add_argument("blend", nargs="?", help=".blend file to open (inside Blender: the file Blender opened)")
    p.add_argument("--object", help="armature object name (default: the only armature, or the active one)")
    p.add_argument("--edit", dest="edits", action="append", type=parse_edit, default=[],
                   metavar="FIRST:LAST:TEXT", help="an instruction over scene frames FIRST..LAST (repeatable)")
    p.add_argument("--save", help="write the result to this .blend")
    p.add_argument("--bvh", help="import this BVH (Blender's importer) instead of using a .blend")
    p.add_argument("--bvh-out", help="export the result with Blender's BVH exporter")
    p.add_argument("--bvh-scale", type=float, default=0.01,
                   help="BVH units to metres on import, and back on export (default 0.01: centimetres)")
    p.add_argument("--frame-range", type=parse_range, metavar="FIRST:LAST", help="frames to work on")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sampler", choices=list(SAMPLERS), help="ddim: 10 steps (default), ddpm: the paper's 100, about 10x slower")
    p.add_argument("--guidance", type=float, help="classifier-free guidance scale (engine default 3)")
    p.add_argument("--no-foot-lock", dest="foot_lock", action="store_false",
                   help="let the edit move planted feet (by default they are held still)")
    p.add_argument("--no-keep-other-parts", dest="keep_other_parts", action="store_false",
                   help="let the edit move body parts the instruction does not name (by default they keep "
                        "the source's pose)")
    p.add_argument("--rejoin-path", dest="continue_path", action="store_false", default=None,
                   help="an edit that ends mid-clip off the original path slides back to it (by default the "
                        "rest of the clip continues from where the edit left the character)")
    p.add_argument("--allow-travel", action="store_true", default=None,
                   help="let an edit move a motion that stays on the spot (a walk cycle) across the floor")
    p.add_argument("--keep-timing", dest="style_pace", action="store_false", default=None,
                   help="a style keeps the source's timing (by default one whose real walks go at another "
                        "pace, such as 'walk like an old man', plays the source at that pace first)")
    p.add_argument("--preview", metavar="SHEET.png",
                   help="also write a contact sheet: the character before and after, at four frames of each edit")
    p.add_argument("--overwrite-inputs", action="store_true",
                   help="allow --save / --bvh-out to replace the job's own .blend or BVH (refused otherwise)")
    p.add_argument("--jobs", help="JSON list of jobs, each with the keys of these options")
    p.add_argument("--shard", type=parse_shard, metavar="K/N",
                   help="run only the K-th of N slices of the jobs (jobs K, K+N, K+2N, ... counting from 1), "
                        "so a farm manager can fan one jobs file out over N tasks")
    p.add_argument("--workers", type=int, metavar="N",
                   help="run the jobs in N processes on this machine, one torch thread each (default 1); with "
                        "--ray, N workers on the cluster (default: one per CPU the cluster has)")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the jobs on a Ray cluster (host:port of its head, or auto), one worker per core, each "
                        "holding the model; every machine must see the jobs' files at the same paths")
    p.add_argument("--skip-existing", action="store_true",
                   help="skip a job whose outputs all exist and are newer than its inputs (to resume a run)")
    p.add_argument("--index", metavar="PAGE.html",
                   help="write one HTML page linking every job's contact sheet and result (default with a jobs "
                        "file whose jobs have previews: refit_previews.html beside the jobs file)")
    p.add_argument("--traceback", action="store_true", help="print the full traceback of unexpected errors")
    return p


#: A jobs file's keys that are paths (relative ones are relative to the jobs file).
PATH_KEYS = ("blend", "save", "bvh", "bvh_out", "preview")


def jobs_from(args) -> list[Job]:
    if args.jobs:
        try:
            items = json.loads(Path(args.jobs).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise JobError(f"cannot read jobs file {args.jobs}: {err}") from err
        if not isinstance(items, list):
            raise JobError(f"jobs file {args.jobs} must hold a JSON list of jobs")
        jobs, problems = [], []
        for i, item in enumerate(items):
            job, found = job_from_json(item, Path(args.jobs).resolve().parent)
            jobs.append(job)
            problems += [f"job {i + 1} in {args.jobs}: {p}" for p in found]
        if problems:       # every problem of the file at once, before any job runs
            raise JobError("\n".join(problems))
        return jobs
    try:
        options = edit_options(**{k: getattr(args, k) for k in OPTION_KEYS})
    except ValueError as err:
        raise JobError(str(err)) from err
    return [Job(blend=args.blend, object=args.object, edits=args.edits, save=args.save, bvh=args.bvh,
                bvh_out=args.bvh_out, bvh_scale=args.bvh_scale, frame_range=args.frame_range, options=options,
                preview=args.preview, overwrite_inputs=args.overwrite_inputs)]


#: The keys of a job (and the options of the command line) that make its EditOptions.
OPTION_KEYS = ("seed", "sampler", "guidance", "foot_lock", "keep_other_parts", "continue_path", "allow_travel",
               "style_pace")


def job_from_json(item, base: Path) -> tuple[Job | None, list[str]]:
    """A jobs file's entry as a Job, and each problem with it in words (the key named)."""
    if not isinstance(item, dict):
        return None, [f"must be an object with keys such as \"blend\" and \"edits\", got {item!r}"]
    problems = [f"unknown key {key!r}" for key in item
                if key not in set(Job.__dataclass_fields__) - {"options"} and key not in OPTION_KEYS]
    for key in (*PATH_KEYS, "object"):
        if item.get(key) is not None and not isinstance(item[key], str):
            problems.append(f"{key} must be a string (a file or object name), got {item[key]!r}")
    edits = item.get("edits", [])
    if not isinstance(edits, list):
        problems.append(f"edits must be a list of [first, last, \"text\"], got {edits!r}")
        edits = []
    for n, e in enumerate(edits):
        if not (isinstance(e, list) and len(e) == 3 and all(_is_int(v) for v in e[:2]) and isinstance(e[2], str)):
            problems.append(f"edits[{n}] must be [first, last, \"text\"] with whole frame numbers, got {e!r}")
        elif e[0] > e[1]:
            problems.append(f"edits[{n}]: first frame {e[0]} is after last frame {e[1]}")
    frame_range = item.get("frame_range")
    if frame_range is not None and not (isinstance(frame_range, list) and len(frame_range) == 2
                                        and all(_is_int(v) for v in frame_range) and frame_range[0] <= frame_range[1]):
        problems.append(f"frame_range must be [first, last] with first <= last, got {frame_range!r}")
    scale = item.get("bvh_scale", 0.01)
    if not (isinstance(scale, (int, float)) and not isinstance(scale, bool) and scale > 0):
        problems.append(f"bvh_scale must be a positive number, got {scale!r}")
    if not isinstance(item.get("overwrite_inputs", False), bool):
        problems.append(f"overwrite_inputs must be true or false, got {item['overwrite_inputs']!r}")
    try:
        options = edit_options(**{k: item[k] for k in OPTION_KEYS if k in item})
    except ValueError as err:
        problems.append(str(err))
    if problems:
        return None, problems
    fields = {k: v for k, v in item.items() if k not in OPTION_KEYS}
    fields["edits"] = [tuple(e) for e in edits]
    if frame_range is not None:
        fields["frame_range"] = tuple(frame_range)
    for key in PATH_KEYS:
        if fields.get(key) and not Path(fields[key]).is_absolute():
            fields[key] = str(base / fields[key])
    return Job(**fields, options=options), []


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def edit_options(**given) -> EditOptions:
    """EditOptions from a job's keys; a key left out (or None) keeps the add-on's default."""
    return replace(ADDON_DEFAULTS, **{k: v for k, v in given.items() if v is not None})


def _pick_armature(bpy, name: str | None):
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise JobError(f"there is no object named {name!r}")
        return obj
    armatures = [o for o in bpy.context.scene.objects if o.type == 'ARMATURE']
    if len(armatures) == 1:
        return armatures[0]
    active = bpy.context.view_layer.objects.active
    if active is not None and active.type == 'ARMATURE':
        return active
    raise JobError(f"{len(armatures)} armatures in the scene: name one with --object")


def check_outputs(job: Job, opened_file: str | None) -> None:
    """JobError when an output would replace one of the job's inputs (the same file, links
    resolved), unless the job allows it; every output must go to another file than the others."""
    inputs = {Path(p).resolve(): p for p in (job.blend, job.bvh, opened_file) if p}
    outputs = [(flag, p) for flag, p in (("--save", job.save), ("--bvh-out", job.bvh_out), ("--preview", job.preview))
               if p]
    if not job.overwrite_inputs:
        for flag, p in outputs:
            if Path(p).resolve() in inputs:
                raise JobError(f"{flag} {p} is this job's input {inputs[Path(p).resolve()]}: write the result to "
                               "another file (or pass --overwrite-inputs to replace it)")
    resolved = [Path(p).resolve() for _, p in outputs]
    if len(set(resolved)) != len(resolved):
        raise JobError("two outputs of this job name the same file: " + ", ".join(p for _, p in outputs))


def _written_atomically(path: Path, write) -> None:
    """``write(tmp)`` into a temporary file beside ``path``, then renamed over it: a crash
    mid-write never leaves half a file in place of a good one."""
    import os
    import tempfile

    path = Path(path).resolve()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    os.remove(tmp)   # a name only: Blender would keep an existing file's old version as .blend1
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _record_history(bpy, obj, result) -> None:
    """The same history the panel keeps (Results, Source, Compare), so a saved .blend opens in
    the panel as if edited there. The add-on's properties (only those) are registered for it
    when no enabled ReFit extension has done so; ``_unregister_history`` takes them away."""
    if not hasattr(bpy.types.Object, "refit"):
        from refit_addon.ui import props

        for cls in props.CLASSES:
            bpy.utils.register_class(cls)
        props.register_pointers()
        _REGISTERED.append(props)
    from refit_addon.ui.ops import record_result

    record_result(obj, result)


_REGISTERED: list = []


def _unregister_history() -> None:
    import bpy

    while _REGISTERED:
        props = _REGISTERED.pop()
        props.unregister_pointers()
        for cls in reversed(props.CLASSES):
            bpy.utils.unregister_class(cls)


def run_job(job: Job, *, opened_by_blender: bool) -> str:
    import bpy

    from refit_addon import api
    from refit_addon.blender.deps import MissingDependencyError

    check_outputs(job, bpy.data.filepath if opened_by_blender else None)
    if job.blend and not opened_by_blender:
        if not Path(job.blend).is_file():
            raise JobError(f"no such .blend file: {job.blend}")
        bpy.ops.wm.open_mainfile(filepath=job.blend)
    elif not opened_by_blender:
        bpy.ops.wm.read_homefile(use_empty=True)
    if job.bvh:
        if not Path(job.bvh).is_file():
            raise JobError(f"no such BVH file: {job.bvh}")
        from refit_addon.core.bvh import check_bvh

        try:   # before Blender's importer sees it: its errors are tracebacks
            check_bvh(job.bvh)
        except (ValueError, OSError) as err:
            raise JobError(f"BVH file {job.bvh}: {err}") from err
        with contextlib.redirect_stdout(io.StringIO()):   # the importer's progress would split the result lines
            bpy.ops.import_anim.bvh(filepath=job.bvh, global_scale=job.bvh_scale, update_scene_fps=True,
                                    update_scene_duration=True)
        obj = bpy.context.view_layer.objects.active if not job.object else _pick_armature(bpy, job.object)
    else:
        obj = _pick_armature(bpy, job.object)
    try:
        result = api.edit_action(obj, job.edits, job.options, frame_range=job.frame_range)
    except (ValueError, MissingDependencyError) as err:
        raise JobError(str(err)) from err
    _record_history(bpy, obj, result)
    outputs = []
    if job.preview:
        from refit_addon.blender.preview import contact_sheet

        spans = [(e.first, e.last, e.text) for e in result.edits] or [(*result.frame_range, "re-fit")]
        contact_sheet(obj, result.source, result.action, spans, Path(job.preview).resolve())
        outputs.append(job.preview)
    if job.bvh_out:   # in the input's convention (Y up, its end sites and frame time), not Blender's Z up
        from refit_addon.blender.bvh import export_bvh

        frames = api.action_frame_range(result.action)
        _written_atomically(job.bvh_out, lambda tmp: export_bvh(obj, result.action, tmp, scale=1.0 / job.bvh_scale,
                                                                frames=frames, like=job.bvh))
        outputs.append(job.bvh_out)
    if job.save:   # a copy: the open file keeps its own path, and no .blend1 is left beside the result
        _written_atomically(job.save, lambda tmp: bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True))
        outputs.append(job.save)
    what = "; ".join(f"{e.first}-{e.last}: {e.text}" for e in result.edits) or "re-fit"
    return (f"{obj.name}: {result.action.name} ({what}), fit error {result.fit_error_cm:.2f} cm"
            + (f" -> {', '.join(outputs)}" if outputs else "")
            + "".join(f"; understood {r.summary()}" for r in result.readings)
            + "".join(f"; note: {n}" for n in result.notes)
            + "".join(f"; warning: {w}" for w in result.warnings))


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


def main(argv: list[str] | None = None) -> int:
    opened_by_blender = argv is None and "--" in sys.argv
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if opened_by_blender else sys.argv[1:]
    parser = build_parser()
    args = parser.parse_args(argv)
    if opened_by_blender and args.blend:
        parser.error("inside Blender, open the .blend with Blender itself: blender -b scene.blend --python ...")
    try:
        jobs = jobs_from(args)
    except JobError as err:
        for line in str(err).splitlines():     # one line per problem
            print(f"refit_batch: error: {line}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        parser.error("--workers must be at least 1")
    if opened_by_blender and ((args.workers or 1) > 1 or args.ray):
        parser.error("--workers and --ray run jobs in processes of the bpy module: run "
                     "python scripts/refit_batch.py --jobs ... --workers N (or --ray ADDRESS), not inside Blender")
    numbers = list(range(1, len(jobs) + 1))
    if args.shard:     # a deterministic slice; lines keep the jobs file's numbers
        k, n = args.shard
        numbers = numbers[k - 1::n]
        jobs = [jobs[i - 1] for i in numbers]
    import time

    start = time.perf_counter()
    outcomes = []
    try:
        for number, job, (status, line, seconds) in zip(numbers, jobs, _run_all(jobs, args, opened_by_blender)):
            label = f"job {number}: " if len(numbers) > 1 or args.shard else ""
            outcomes.append((number, job, status, line, seconds))
            if status == "failed":
                print(f"refit_batch: error: {label}{line}", file=sys.stderr, flush=True)
            else:
                print(f"refit_batch: {label}{'skipped: ' if status == 'skipped' else ''}{line}", flush=True)
    except RayUnavailable as err:
        print(f"refit_batch: error: {err}", file=sys.stderr)
        return 2
    if len(outcomes) > 1:
        for text in summary(outcomes, time.perf_counter() - start):
            print(f"refit_batch: {text}", flush=True)
    index = args.index or (Path(args.jobs).resolve().parent / "refit_previews.html"
                           if args.jobs and any(job.preview for job in jobs) else None)
    if index:
        _written_atomically(Path(index), lambda tmp: Path(tmp).write_text(preview_index(outcomes, Path(index))))
        print(f"refit_batch: contact sheets linked from {index}", flush=True)
    return 1 if any(o[2] == "failed" for o in outcomes) else 0


def summary(outcomes, seconds: float) -> list[str]:
    """What a TD acts on: how many jobs were done, failed (each with its reason) or skipped,
    and the time in all and per job."""
    import statistics

    counts = {s: sum(o[2] == s for o in outcomes) for s in ("done", "failed", "skipped")}
    ran = [o[4] for o in outcomes if o[2] != "skipped"]
    lines = [f"summary: {len(outcomes)} jobs: {counts['done']} done, {counts['failed']} failed, "
             f"{counts['skipped']} skipped; {seconds:.1f} s in all"
             + (f", per job {statistics.median(ran):.1f} s median, {max(ran):.1f} s max" if ran else "")]
    lines += [f"failed: job {number}: {line}" for number, _, status, line, _ in outcomes if status == "failed"]
    return lines


def preview_index(outcomes, page: Path) -> str:
    """One HTML page: each job's contact sheet (linked, relative to the page) and its line."""
    import html
    import os

    rows = []
    for number, job, status, line, seconds in outcomes:
        sheet = ""
        if job.preview and Path(job.preview).exists():
            href = html.escape(os.path.relpath(Path(job.preview).resolve(), page.resolve().parent))
            sheet = f'<a href="{href}"><img src="{href}" width="480"></a>'
        source = html.escape(Path(job.bvh or job.blend or "").name)
        rows.append(f"<tr class=\"{status}\"><td>{number}</td><td>{source}</td><td>{sheet}</td>"
                    f"<td>{html.escape(status)}: {html.escape(line)}<br>{seconds:.1f} s</td></tr>")
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>ReFit batch previews</title>\n"
            "<style>body{font-family:sans-serif} td{vertical-align:top;padding:4px} "
            "tr.failed{background:#fdd} tr.skipped{color:#888}</style></head><body>\n"
            f"<h1>ReFit batch: {len(outcomes)} jobs</h1>\n<table>\n<tr><th>job</th><th>input</th><th>contact sheet"
            "</th><th>result</th></tr>\n" + "\n".join(rows) + "\n</table></body></html>\n")


def run_reported(job: Job, opened_by_blender: bool = False, show_traceback: bool = False,
                 skip_existing: bool = False) -> tuple[str, str, float]:
    """("done", the result line), ("failed", the one-line reason) or ("skipped", why), and the
    seconds it took: a job never raises, so the others always run."""
    import time

    start = time.perf_counter()
    try:
        if skip_existing and outputs_are_current(job):
            return "skipped", "its outputs exist and are newer than its inputs", 0.0
        return "done", run_job(job, opened_by_blender=opened_by_blender), time.perf_counter() - start
    except (JobError, RuntimeError, OSError) as err:  # RuntimeError: a Blender operator's report
        return "failed", _one_line(err), time.perf_counter() - start
    except Exception as err:  # a bug: still one line (and the traceback on request), never silent
        if show_traceback:
            traceback.print_exc()
        return "failed", f"unexpected {type(err).__name__}: {_one_line(err)}", time.perf_counter() - start
    finally:
        _unregister_history()


def outputs_are_current(job: Job) -> bool:
    """True when the job writes something and every output exists, newer than every input."""
    outputs = [Path(p) for p in (job.save, job.bvh_out, job.preview) if p]
    inputs = [Path(p) for p in (job.blend, job.bvh) if p]
    if not outputs or not all(p.exists() for p in outputs):
        return False
    newest_input = max((p.stat().st_mtime for p in inputs if p.exists()), default=0.0)
    return min(p.stat().st_mtime for p in outputs) >= newest_input


def _run_all(jobs: list[Job], args, opened_by_blender: bool):
    """Each job's (status, line, seconds), in the jobs' order: here, in ``--workers``
    processes, or on a ``--ray`` cluster, each worker loading the model once and using one
    torch thread."""
    if args.ray:
        yield from _run_on_ray(jobs, args)
        return
    if (args.workers or 1) <= 1 or len(jobs) <= 1:
        for job in jobs:
            yield run_reported(job, opened_by_blender and not args.jobs, args.traceback, args.skip_existing)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")   # a fresh interpreter: bpy is not fork-safe
    with ProcessPoolExecutor(max_workers=min(args.workers, len(jobs)), mp_context=context,
                             initializer=_worker_start) as pool:
        futures = [pool.submit(run_reported, job, False, args.traceback, args.skip_existing) for job in jobs]
        for future in futures:
            try:
                yield future.result()
            except Exception as err:   # the worker process died (killed, out of memory)
                yield "failed", f"the worker running this job stopped: {type(err).__name__}: {_one_line(err)}", 0.0


def _run_on_ray(jobs: list[Job], args):
    """Jobs on a Ray cluster: one actor per worker core holds the model and runs one job at a
    time. A job is never retried (a job that was running when its worker died may have written
    its outputs; they are written whole, and running it again would write them twice); the dead
    worker is replaced and the other jobs go on."""
    import logging
    import os
    from collections import deque

    try:
        import ray
    except ImportError as err:
        raise RayUnavailable("--ray needs Ray on this machine and the cluster's: pip install ray") from err
    if args.ray != "auto":   # Ray itself retries an address nobody answers at for minutes
        _check_reachable(args.ray)
    try:
        ray.init(address=args.ray, logging_level=logging.ERROR, log_to_driver=False)
    except Exception as err:   # Ray raises ConnectionError, AuthenticationError, RuntimeError ...
        raise RayUnavailable(f"cannot reach the Ray cluster at {args.ray}: {_one_line(err)}") from err
    try:
        count = min(args.workers or max(1, int(ray.cluster_resources().get("CPU", 1))), len(jobs))
        worker = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(RayBatchWorker)
        # Paths as this machine resolves them: the cluster's machines see the same storage.
        jobs = [replace(job, **{k: os.path.abspath(getattr(job, k)) for k in PATH_KEYS if getattr(job, k)})
                for job in jobs]
        idle = [worker.remote(str(ROOT)) for _ in range(count)]
        waiting, running, results, next_out = deque(enumerate(jobs)), {}, {}, 0
        while waiting or running:
            while idle and waiting:
                actor = idle.pop()
                i, job = waiting.popleft()
                running[actor.run.remote(job, args.traceback, args.skip_existing)] = (i, actor)
            (ref,), _ = ray.wait(list(running), num_returns=1)
            i, actor = running.pop(ref)
            try:
                results[i] = ray.get(ref)
                idle.append(actor)
            except ray.exceptions.RayActorError as err:   # killed, out of memory, its machine gone
                results[i] = ("failed", f"the Ray worker running this job stopped: {_ray_reason(err)}", 0.0)
                idle.append(worker.remote(str(ROOT)))
            while next_out in results:
                yield results.pop(next_out)
                next_out += 1
    finally:
        ray.shutdown()


def _check_reachable(address: str) -> None:
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise RayUnavailable(f"--ray takes the head's host:port (or auto), got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as err:
        raise RayUnavailable(f"no Ray cluster answers at {address}: {err.strerror or err}") from err


def _ray_reason(err: BaseException) -> str:
    """Ray's first sentence, and which process on which machine, out of its long report."""
    import re

    text = _one_line(err)
    where = [f"{key} {m[1]}" for key in ("pid", "ip") if (m := re.search(rf"\b{key}: (\S+)", text))]
    how = re.search(r"Worker exit type: (\w+)", text)
    details = ", ".join(where + ([how[1]] if how else []))
    return text.split(". ")[0].rstrip(".") + (f" ({details})" if details else "")


class RayBatchWorker:
    """A Ray actor, one torch thread: this script's functions travel with it (Ray pickles them),
    the add-on is imported from the shared checkout, and the model loaded by the first job
    stays for the next."""

    def __init__(self, root: str):
        if root not in sys.path:
            sys.path.insert(0, root)
        _worker_start()

    def run(self, job: Job, show_traceback: bool, skip_existing: bool):
        return run_reported(job, False, show_traceback, skip_existing)


def _worker_start() -> None:
    import torch

    torch.set_num_threads(1)


if __name__ == "__main__":
    sys.exit(main())
