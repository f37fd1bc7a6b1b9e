"""Batch throughput: files per minute through ``refit_batch.py --jobs`` with 1 and 2 workers
and on a local Ray cluster, in one run.

The same jobs each time: held-out Bandai BVH clips (test split, from --data), each imported
with Blender's importer, edited ("raise the right hand higher" over frames 10-60, the
add-on's default sampler) and exported to a temporary folder. Each run is one process tree
started fresh, so imports and model loading count, as they do for a TD; the Ray cluster is
started before the clock (a TD's cluster is up), its workers are not.

Each way runs the files once and then three times over (the same files again, other outputs),
so the workers' start weighs less, as in a library of thousands of files. The outputs of every way are compared byte for
byte. Two processes of plain Python arithmetic against one doing both (the median of three)
say what this machine's cores give at best.

    python scripts/benchmark_batch.py [--data ../shared/data] [--files 20] [--workers 1 2] [--no-ray]
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))

from refit_addon.core.bvh import read_frame_info  # noqa: E402
from refit_addon.core.splits import split_of  # noqa: E402

SPIN = "s = 0\nfor i in range(15_000_000):\n    s += i * i\n"


def held_out_clips(data: Path, n: int, folder: Path) -> list[Path]:
    out = []
    with tarfile.open(data / "bandai-namco.tar.xz", "r:xz") as tf:
        for member in tf:
            stem = Path(member.name).stem
            if member.name.endswith(".bvh") and split_of("bandai-namco", stem) == "test":
                data = tf.extractfile(member).read()
                if read_frame_info(io.BytesIO(data))[0] < 90:   # the edit's frames 10-60 of at least 90
                    continue
                path = folder / f"{stem}.bvh"
                path.write_bytes(data)
                out.append(path)
                if len(out) == n:
                    break
    return out


def machine_ceiling(repeats: int = 3) -> float:
    """How much faster two processes of independent CPU work finish than one doing both."""
    ratios = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", SPIN * 2], check=True)
        one = time.perf_counter() - start
        start = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(2)]
        for p in procs:
            p.wait()
        ratios.append(one / (time.perf_counter() - start))
    return sorted(ratios)[len(ratios) // 2]


def run_batch(clips, folder: Path, tag: str, rounds: int, how: list[str], env=None):
    """Seconds and files done for ``rounds`` passes over the clips; the outputs' paths."""
    outputs = [folder / f"{c.stem}.{tag}.{r}.out.bvh" for r in range(rounds) for c in clips]
    jobs = folder / f"jobs.{tag}.{rounds}.json"
    jobs.write_text(json.dumps([{"bvh": str(c), "edits": [[10, 60, "raise the right hand higher"]],
                                 "frame_range": [1, 90], "bvh_out": str(out)}
                                for out, c in zip(outputs, clips * rounds)]))
    start = time.perf_counter()
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "refit_batch.py"), "--jobs", str(jobs), *how],
                          capture_output=True, text=True, env=env)
    seconds = time.perf_counter() - start
    ok = sum(line.startswith("refit_batch: job ") for line in done.stdout.splitlines())
    if done.returncode != 0 or ok != len(outputs):
        print(done.stderr[-2000:], file=sys.stderr)
    return seconds, ok, outputs


def measure(name: str, clips, folder: Path, how: list[str], env=None):
    once, ok1, outputs = run_batch(clips, folder, name, 1, how, env)
    thrice, ok3, _ = run_batch(clips, folder, name, 3, how, env)
    print(f"  {name}: {ok1} of {len(clips)} files in {once:.1f} s = {60 * ok1 / once:.1f} files/min; "
          f"{ok3} of {3 * len(clips)} in {thrice:.1f} s = {60 * ok3 / thrice:.1f} files/min", flush=True)
    return 60 * ok1 / once, 60 * ok3 / thrice, outputs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--files", type=int, default=20)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--no-ray", dest="ray", action="store_false", help="leave out the local Ray cluster")
    args = ap.parse_args(argv)
    print(f"machine: two processes of plain Python arithmetic finish {machine_ceiling():.2f}x faster than one "
          f"doing both", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        clips = held_out_clips(args.data, args.files, tmp)
        print(f"{len(clips)} held-out Bandai clips; edit 10-60 'raise the right hand higher', BVH out", flush=True)
        rates = {}
        for workers in args.workers:
            rates[f"{workers} worker(s)"] = measure(f"{workers} worker(s)", clips, tmp, ["--workers", str(workers)])
        if args.ray:
            from ray_cluster import local_ray_cluster

            cpus = max(args.workers)
            with local_ray_cluster(cpus=cpus) as (address, env):
                rates[f"Ray ({cpus} CPUs)"] = measure(f"Ray ({cpus} CPUs)", clips, tmp, ["--ray", address], env)
        names = list(rates)
        pairs = [(names[0], n) for n in names[1:]]
        if args.ray and len(names) > 2:   # Ray against the most workers
            pairs.append((names[-2], names[-1]))
        for base, name in pairs:
            (once0, thrice0, outputs0), (once, thrice, outputs) = rates[base], rates[name]
            same = all(a.read_bytes() == b.read_bytes() for a, b in zip(outputs, outputs0))
            print(f"  {name} vs {base}: {once / once0:.2f}x ({len(clips)} files), {thrice / thrice0:.2f}x "
                  f"({3 * len(clips)}); "
                  f"outputs {'byte-identical' if same else 'DIFFER'}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
