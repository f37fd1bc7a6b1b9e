"""A throwaway Ray cluster on this machine, for the tests and ``benchmark_batch.py``.

``ray start --head --block`` in its own process group, with its own authentication token
and temporary folder, so it never meets another Ray on the machine and is torn down whole.
A real cluster is started the same way on its head node (see the README).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


@contextlib.contextmanager
def local_ray_cluster(cpus: int = 2, timeout: float = 60.0):
    """Yield (address, env): pass ``--ray address`` to refit_batch.py, run with ``env``."""
    folder = Path(tempfile.mkdtemp(prefix="refit-ray-", dir="/tmp"))   # short: Ray's socket paths have a limit
    token = folder / "token"
    token.write_text(secrets.token_hex(32))
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token)}
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = Path(sys.executable).with_name("ray")
    head = subprocess.Popen([str(ray), "start", "--head", "--block", f"--port={port}", f"--num-cpus={cpus}",
                             "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={folder / 't'}"],
                            env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + timeout
        while not _answers(port):
            if head.poll() is not None:
                raise RuntimeError(f"ray start failed: {head.stderr.read().decode()[-2000:]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"ray start did not answer on port {port} within {timeout:.0f} s")
            time.sleep(0.2)
        yield f"127.0.0.1:{port}", env
    finally:
        head.send_signal(signal.SIGINT)   # --block stops the processes it started on Ctrl-C
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):   # anything left of the group
            os.killpg(head.pid, signal.SIGKILL)
        head.wait()
        head.stderr.close()
        shutil.rmtree(folder, ignore_errors=True)


def _answers(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
        return True
    except OSError:
        return False
