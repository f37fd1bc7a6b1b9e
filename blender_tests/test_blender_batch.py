"""scripts/refit_batch.py on the bpy module: .blend in/out, BVH in/out, job files, one-line failures."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT

BATCH = ROOT / "scripts" / "refit_batch.py"


def _batch(*args, timeout=240):
    return subprocess.run([sys.executable, str(BATCH), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


@pytest.fixture
def walk_blend(refit, walking_rig, tmp_path):
    import bpy

    path = tmp_path / "walk.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    return path


def test_blend_in_blend_out(refit, walk_blend, tmp_path):
    import bpy

    out = tmp_path / "out.blend"
    done = _batch(walk_blend, "--object", "Armature", "--frame-range", "1:24", "--save", out)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1].startswith("refit_batch: Armature: walk.refit (re-fit), fit error")
    bpy.ops.wm.open_mainfile(filepath=str(out))
    obj = bpy.data.objects["Armature"]
    assert obj.animation_data.action.name == "walk.refit"
    assert "walk" in bpy.data.actions  # the source is kept
    # The panel's history, as if edited there: Results, Source and Compare work on it.
    (item,) = obj.refit.history
    assert item.action == obj.animation_data.action and item.source == bpy.data.actions["walk"]
    assert obj.refit.source_action == bpy.data.actions["walk"] and item.summary == "Re-fit (no edits)"
    assert bpy.ops.refit.compare() == {'FINISHED'} and obj.animation_data.action.name == "walk"


def test_failures_are_one_line(refit, walk_blend, tmp_path):
    done = _batch(walk_blend, "--object", "Nope")
    assert done.returncode == 1
    assert done.stderr.strip() == "refit_batch: error: there is no object named 'Nope'"
    done = _batch(walk_blend, "--edit", "5:10: ")
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == \
        "refit_batch: error: the edit over frames 5-10 has no instruction: type what to change"
    done = _batch(walk_blend, "--edit", "five:10:wave")
    assert done.returncode == 2 and "FIRST and LAST must be frame numbers" in done.stderr


def test_jobs_file(refit, walk_blend, tmp_path):
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([
        {"blend": walk_blend.name, "frame_range": [1, 16], "save": "a.blend"},
        {"blend": walk_blend.name, "edits": [[40, 90, "wave"]]},
    ]))
    done = _batch("--jobs", jobs)
    assert done.returncode == 1
    assert "refit_batch: job 1: Armature: walk.refit (re-fit)" in done.stdout
    assert (tmp_path / "a.blend").exists()
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("refit_batch: error: job 2: edit 'wave' covers frames 40-90, outside")


def test_bvh_in_bvh_out(refit, bandai_bvh, tmp_path):
    out = tmp_path / "out.bvh"
    done = _batch("--bvh", bandai_bvh, "--frame-range", "1:30", "--bvh-out", out)
    assert done.returncode == 0, done.stderr
    assert "fit error" in done.stdout and out.exists()
    text, original = out.read_text(), bandai_bvh.read_text()
    joints = lambda t: [ln.split()[1] for ln in t.splitlines() if ln.strip().startswith(("ROOT", "JOINT"))]  # noqa: E731
    assert joints(text) == joints(original)
    frames = lambda t: next(ln for ln in t.splitlines() if ln.startswith("Frames:")).split()[1]  # noqa: E731
    assert frames(text) == frames(original)


def test_engine_switches_reach_the_job(monkeypatch):
    import importlib.util

    spec = importlib.util.spec_from_file_location("refit_batch", BATCH)
    batch = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "refit_batch", batch)   # dataclasses look their module up
    spec.loader.exec_module(batch)
    parser = batch.build_parser()
    (default,) = batch.jobs_from(parser.parse_args(["scene.blend", "--edit", "0:10:raise the right arm"]))
    (off,) = batch.jobs_from(parser.parse_args(["scene.blend", "--edit", "0:10:raise the right arm",
                                                "--no-keep-other-parts", "--no-foot-lock", "--rejoin-path"]))
    assert (default.options.keep_other_parts, default.options.foot_lock) == (True, True)
    assert default.options.continue_path is True                   # the add-on's default for locomotion
    assert (off.options.keep_other_parts, off.options.foot_lock, off.options.continue_path) == (False, False, False)
    job, problems = batch.job_from_json({"blend": "a.blend", "continue_path": False}, Path("."))
    assert not problems and job.options.continue_path is False
    assert default.options.allow_travel is False
    (travel,) = batch.jobs_from(parser.parse_args(["scene.blend", "--allow-travel"]))
    assert travel.options.allow_travel is True
    (timing,) = batch.jobs_from(parser.parse_args(["scene.blend", "--keep-timing"]))
    assert default.options.style_pace is True and timing.options.style_pace is False
    job, problems = batch.job_from_json({"blend": "a.blend", "style_pace": False}, Path("."))
    assert not problems and job.options.style_pace is False
    assert default.options.sampler == "ddim"                       # the add-on's default


def test_a_jobs_file_with_bad_option_values_is_refused_in_words(tmp_path):
    """Options are checked once, when the jobs file is read: the job and the value named,
    exit code 2, nothing run."""
    jobs = tmp_path / "jobs.json"
    for item, words in (({"foot_lock": "no"}, "foot_lock must be true or false"),
                        ({"seed": 2 ** 70}, "seed must be a whole number"),
                        ({"guidance": "3"}, "guidance must be a number"),
                        ({"sampler": "euler"}, "sampler must be 'ddim'")):
        jobs.write_text(json.dumps([{"blend": "a.blend"}, {"blend": "a.blend", **item}]))
        done = _batch("--jobs", jobs)
        assert done.returncode == 2, done.stderr
        assert done.stderr.startswith(f"refit_batch: error: job 2 in {jobs}: {words}"), done.stderr


def test_preview_writes_a_contact_sheet_of_the_character(refit, bandai_bvh, tmp_path):
    """--preview renders the result (a BVH rig without a mesh gets one per bone) beside the
    source, and leaves nothing of the render behind in the saved file."""
    import bpy
    import numpy as np

    sheet, out = tmp_path / "sheet.png", tmp_path / "out.blend"
    done = _batch("--bvh", bandai_bvh, "--frame-range", "1:60", "--edit", "10:50:raise the right hand higher",
                  "--preview", sheet, "--save", out)
    assert done.returncode == 0, done.stderr
    assert str(sheet) in done.stdout
    image = bpy.data.images.load(str(sheet))
    try:
        assert tuple(image.size) == (4 * 320, 2 * 240)
        pixels = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
        image.pixels.foreach_get(pixels)
        rgb = pixels.reshape(480, 1280, 4)[..., :3]
        assert (rgb.std(axis=(0, 1)) > 0.02).all()         # something was drawn, not a blank frame
        top, bottom = rgb[240:], rgb[:240]                  # Blender's rows run bottom first
        assert np.abs(top - bottom).mean() > 1e-3           # the edit shows
    finally:
        bpy.data.images.remove(image)
    bpy.ops.wm.open_mainfile(filepath=str(out))
    assert not [o.name for o in bpy.data.objects if o.name.startswith("ReFit preview")]


def test_an_output_that_is_the_jobs_input_is_refused_and_the_input_survives(refit, bandai_bvh, walk_blend, tmp_path):
    """--bvh-out onto the BVH read, or --save onto the .blend opened (links resolved), is
    refused in one line, exit 1, the file byte-identical; --overwrite-inputs allows it."""
    import os

    bvh = tmp_path / "in.bvh"
    bvh.write_bytes(bandai_bvh.read_bytes())
    link = tmp_path / "link.bvh"
    os.symlink(bvh, link)
    before = bvh.read_bytes()
    for out in (bvh, link):
        done = _batch("--bvh", bvh, "--frame-range", "1:20", "--bvh-out", out)
        assert done.returncode == 1
        assert "is this job's input" in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert bvh.read_bytes() == before
    blend_before = walk_blend.read_bytes()
    done = _batch(walk_blend, "--frame-range", "1:12", "--save", walk_blend)
    assert done.returncode == 1 and "--save" in done.stderr and walk_blend.read_bytes() == blend_before
    done = _batch("--bvh", bvh, "--frame-range", "1:20", "--bvh-out", bvh, "--overwrite-inputs")
    assert done.returncode == 0, done.stderr
    assert bvh.read_bytes() != before and bvh.read_bytes().startswith(b"HIERARCHY")


def test_outputs_are_written_whole_and_leave_no_temporary_files(refit, walk_blend, tmp_path):
    out = tmp_path / "out" / "result.blend"
    out.parent.mkdir()
    done = _batch(walk_blend, "--frame-range", "1:12", "--save", out)
    assert done.returncode == 0, done.stderr
    assert [p.name for p in out.parent.iterdir()] == ["result.blend"]       # no .blend1, no temporary
    assert out.read_bytes()[:7] == b"BLENDER" or out.read_bytes()[:4] == b"\x28\xb5\x2f\xfd"   # zstd (Blender 5)


def test_a_bad_jobs_file_is_answered_in_full_before_any_job_runs(tmp_path):
    """Every problem of every job, one line each with the job and key named, exit 2."""
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([
        {"blend": "a.blend", "edits": None},
        5,
        ["x"],
        {"blend": "a.blend", "edits": [[5]], "frame_range": [9, 3], "bvh_scale": -1, "color": "red"},
        {"blend": "a.blend", "edits": [[30, 10, "wave"]], "overwrite_inputs": "yes"},
    ]))
    done = _batch("--jobs", jobs)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    expected = [("job 1", "edits must be a list"), ("job 2", "must be an object"), ("job 3", "must be an object"),
                ("job 4", "unknown key 'color'"), ("job 4", "edits[0] must be"), ("job 4", "frame_range must be"),
                ("job 4", "bvh_scale must be a positive number"), ("job 5", "first frame 30 is after last frame 10"),
                ("job 5", "overwrite_inputs must be true or false")]
    for job, words in expected:
        assert any(line.startswith(f"refit_batch: error: {job} in {jobs}: ") and words in line for line in lines), \
            (job, words, lines)
    assert len(lines) == len(expected) and "Traceback" not in done.stderr
    assert not done.stdout.strip()


def test_a_reversed_range_on_the_command_line_is_a_bad_argument(tmp_path):
    for args in (["--edit", "30:10:wave"], ["--frame-range", "30:10"]):
        done = _batch("scene.blend", *args)
        assert done.returncode == 2 and "is after LAST" in done.stderr, done.stderr


def test_a_corrupt_bvh_is_refused_in_one_line_before_blenders_importer(refit, bandai_bvh, tmp_path):
    text = bandai_bvh.read_text()
    cut = tmp_path / "cut.bvh"
    cut.write_text(text[: len(text) // 2].rsplit("\n", 1)[0] + "\n")       # cut off mid-motion
    zero = tmp_path / "zero.bvh"
    zero.write_text(text.replace("Frame Time:", "Frame Time: 0 #", 1).replace("0 # ", "0\n#", 1))
    for path, words in ((cut, "frame rows (cut off?)"), (zero, "Frame Time")):
        out = tmp_path / f"{path.stem}_out.bvh"
        done = _batch("--bvh", path, "--bvh-out", out)
        assert done.returncode == 1, done.stderr
        (line,) = done.stderr.strip().splitlines()
        assert line.startswith(f"refit_batch: error: BVH file {path}: ") and words in line, line
        assert not out.exists()


def test_jobs_run_in_worker_processes_and_report_in_order(refit, walk_blend, tmp_path):
    """--workers 2: the same lines as one process, in the jobs file's order; a failing job
    is reported and the others finish."""
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([
        {"blend": walk_blend.name, "frame_range": [1, 12], "save": "a.blend"},
        {"blend": walk_blend.name, "object": "Nope"},
        {"blend": walk_blend.name, "frame_range": [1, 12], "save": "c.blend"},
    ]))
    done = _batch("--jobs", jobs, "--workers", "2")
    assert done.returncode == 1, done.stderr
    out = [line for line in done.stdout.splitlines() if line.startswith("refit_batch: job")]   # not Blender's own
    assert [line.split(":")[1].strip() for line in out] == ["job 1", "job 3"]
    assert done.stderr.strip() == "refit_batch: error: job 2: there is no object named 'Nope'"
    assert (tmp_path / "a.blend").exists() and (tmp_path / "c.blend").exists()
    # The summary a TD acts on: counts, the failure with its reason, times.
    summary = next(line for line in done.stdout.splitlines() if line.startswith("refit_batch: summary:"))
    assert summary.startswith("refit_batch: summary: 3 jobs: 2 done, 1 failed, 0 skipped; ")
    assert "per job" in summary and "median" in summary
    assert "refit_batch: failed: job 2: there is no object named 'Nope'" in done.stdout
    # --skip-existing resumes: jobs whose outputs are there and newer are not run again.
    again = _batch("--jobs", jobs, "--skip-existing")
    assert "refit_batch: job 1: skipped: its outputs exist and are newer than its inputs" in again.stdout
    assert "2 done" not in again.stdout and ", 2 skipped;" in again.stdout


def test_previews_get_one_index_page(refit, bandai_bvh, tmp_path):
    """With previews in a jobs file, one HTML page links every contact sheet and result line."""
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([
        {"bvh": str(bandai_bvh), "frame_range": [1, 30], "preview": "one.png"},
        {"bvh": str(bandai_bvh), "frame_range": [1, 30], "object": "Nope", "preview": "two.png"},
    ]))
    done = _batch("--jobs", jobs)
    page = tmp_path / "refit_previews.html"
    assert done.returncode == 1 and page.exists(), done.stderr
    text = page.read_text()
    assert '<a href="one.png"><img src="one.png"' in text and (tmp_path / "one.png").exists()
    assert 'class="failed"' in text and "there is no object named" in text


def test_shards_split_a_jobs_file_deterministically(refit, walk_blend, tmp_path):
    """--shard K/N runs jobs K, K+N, ...: the shards together run every job once."""
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([{"blend": walk_blend.name, "frame_range": [1, 8], "save": f"{i}.blend"}
                                for i in range(1, 6)]))
    seen = []
    for k in (1, 2):
        done = _batch("--jobs", jobs, "--shard", f"{k}/2")
        assert done.returncode == 0, done.stderr
        seen += [line.split(":")[1].strip() for line in done.stdout.splitlines()
                 if line.startswith("refit_batch: job")]
    assert sorted(seen) == [f"job {i}" for i in range(1, 6)] and seen[:3] == ["job 1", "job 3", "job 5"]
    assert sorted(p.name for p in tmp_path.glob("[0-9].blend")) == [f"{i}.blend" for i in range(1, 6)]
    done = _batch("--jobs", jobs, "--shard", "3/2")
    assert done.returncode == 2 and "K must be from 1 to N" in done.stderr


def test_the_batch_prints_how_it_read_each_instruction(refit, walk_blend):
    """Each job's line says how the instruction was read, and warns about text ReFit does not know."""
    done = _batch(walk_blend, "--object", "Armature", "--edit", "5:20:asdfgh", "--sampler", "ddim")
    assert done.returncode == 0, done.stderr
    line = done.stdout.strip().splitlines()[-1]
    assert "; understood 'asdfgh': " in line and ", like '" in line
    assert "; warning: ReFit does not know 'asdfgh'; closest: '" in line


def test_the_batch_says_when_a_speed_re_timed_the_source(refit, walk_blend):
    """A speed reads as one and re-times the source; the job's line says at what rate."""
    import re

    done = _batch(walk_blend, "--object", "Armature", "--edit", "5:30:walk slower", "--sampler", "ddim")
    assert done.returncode == 0, done.stderr
    line = done.stdout.strip().splitlines()[-1]
    assert "; understood 'walk slower': adjustment edit of " in line
    assert re.search(r"; note: 'walk slower' over frames 5-30 plays the original \d\.\d\d times as fast", line), line


def _ray_processes(title: str) -> list[int]:
    """PIDs of the Ray worker processes whose title is ``title`` (Ray names them after the task)."""
    done = subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True)
    return [int(line.split(None, 1)[0]) for line in done.stdout.splitlines()[1:]
            if line.split(None, 1)[1].strip() == title]


def test_ray_runs_the_jobs_file_like_one_process_and_survives_a_killed_worker(refit, walk_blend, tmp_path):
    """--ray on a local cluster of two worker processes: the lines in the jobs file's order, a
    failing job and a killed worker reported while the others finish, the killed job never run
    again, and every output byte-identical to the same jobs run in one process."""
    pytest.importorskip("ray")
    import os
    import signal
    import time

    sys.path.insert(0, str(ROOT / "scripts"))
    from ray_cluster import local_ray_cluster

    edit = [[3, 10, "raise the right hand higher"]]
    jobs = [{"blend": walk_blend.name, "frame_range": [1, 14], "edits": edit, "bvh_out": f"{i}.{{way}}.bvh"}
            for i in range(1, 6)]
    jobs[4] = {"blend": walk_blend.name, "object": "Nope", "bvh_out": "5.{way}.bvh"}   # after the kill
    for way in ("one", "ray"):
        (tmp_path / f"{way}.json").write_text(json.dumps(
            [{**job, "bvh_out": job["bvh_out"].format(way=way)} for job in jobs]))
    assert _batch("--jobs", tmp_path / "one.json").returncode == 1
    with local_ray_cluster(cpus=2) as (address, env):
        run = subprocess.Popen([sys.executable, str(BATCH), "--jobs", str(tmp_path / "ray.json"), "--ray", address],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
        deadline = time.monotonic() + 120
        while not (running := _ray_processes("ray::RayBatchWorker.run")) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert running, "no Ray worker started a job"
        os.kill(running[0], signal.SIGKILL)
        out, err = run.communicate(timeout=240)
    assert run.returncode == 1, err
    lines = [line for line in out.splitlines() if line.startswith("refit_batch: job")]
    failures = [line for line in err.splitlines() if line.startswith("refit_batch: error: job")]
    numbers = [int(re.match(r"refit_batch: (?:error: )?job (\d+):", line)[1]) for line in lines + failures]
    assert sorted(numbers) == [1, 2, 3, 4, 5] and numbers[:len(lines)] == sorted(numbers[:len(lines)])
    assert "refit_batch: error: job 5: there is no object named 'Nope'" in failures
    killed = [line for line in failures if "the Ray worker running this job stopped" in line]
    assert len(killed) == 1 and len(lines) == 3, err
    killed_job = int(re.match(r"refit_batch: error: job (\d+):", killed[0])[1])
    assert not (tmp_path / f"{killed_job}.ray.bvh").exists()   # not run again by a new worker
    assert "summary: 5 jobs: 3 done, 2 failed, 0 skipped" in out
    for n in {1, 2, 3, 4} - {killed_job}:
        assert (tmp_path / f"{n}.ray.bvh").read_bytes() == (tmp_path / f"{n}.one.bvh").read_bytes(), n


def test_ray_that_cannot_be_reached_is_a_bad_argument_in_one_line(tmp_path):
    pytest.importorskip("ray")
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([{"bvh": "x.bvh"}]))
    done = _batch("--jobs", jobs, "--ray", "127.0.0.1:1")
    assert done.returncode == 2
    assert done.stderr.strip() == "refit_batch: error: no Ray cluster answers at 127.0.0.1:1: Connection refused"


def test_the_single_machine_batch_never_imports_ray(refit, walk_blend, tmp_path):
    """Ray is optional: with it made unimportable, a job still runs (and --ray says what is missing)."""
    code = ("import runpy, sys; sys.modules['ray'] = None; sys.argv = sys.argv[1:]; "
            "runpy.run_path(sys.argv[0], run_name='__main__')")
    job = [str(BATCH), str(walk_blend), "--frame-range", "1:8", "--save", str(tmp_path / "out.blend")]
    done = subprocess.run([sys.executable, "-c", code, *job], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0 and (tmp_path / "out.blend").exists(), done.stderr
    done = subprocess.run([sys.executable, "-c", code, *job, "--ray", "auto"], capture_output=True, text=True,
                          timeout=240)
    assert done.returncode == 2
    assert done.stderr.strip() == "refit_batch: error: --ray needs Ray on this machine and the cluster's: pip install ray"
