"""Batch throughput: files per minute through ``refit_batch.py --jobs`` with 1 and 2 workers.

The same jobs each time, in one run: held-out Bandai BVH clips (test split, from --data),
each imported with Blender's importer, edited ("raise the right hand higher" over frames
10-60, the add-on's default sampler) and exported to a temporary folder. Each run is one
process tree started fresh, so model loading and imports count, as they do for a TD.

    python scripts/benchmark_batch.py [--data ../shared/data] [--files 20] [--workers 1 2]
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

from refit_addon.core.bvh import read_frame_info  # noqa: E402
from refit_addon.core.splits import split_of  # noqa: E402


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--files", type=int, default=20)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        clips = held_out_clips(args.data, args.files, tmp)
        print(f"{len(clips)} held-out Bandai clips; edit 10-60 'raise the right hand higher', BVH out", flush=True)
        for workers in args.workers:
            jobs = tmp / f"jobs{workers}.json"
            jobs.write_text(json.dumps([{"bvh": str(c), "edits": [[10, 60, "raise the right hand higher"]],
                                         "frame_range": [1, 90], "bvh_out": str(tmp / f"{c.stem}.{workers}.out.bvh")}
                                        for c in clips]))
            start = time.perf_counter()
            done = subprocess.run([sys.executable, str(ROOT / "scripts" / "refit_batch.py"), "--jobs", str(jobs),
                                   "--workers", str(workers)], capture_output=True, text=True)
            seconds = time.perf_counter() - start
            ok = sum(line.startswith("refit_batch: job") for line in done.stdout.splitlines())
            print(f"  {workers} worker(s): {ok} of {len(clips)} files in {seconds:.1f} s = "
                  f"{60 * ok / seconds:.1f} files/min (exit {done.returncode})", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
