"""Torch thread settings for ReFit's many-tiny-ops workloads (sampling, pose fitting)."""

import contextlib

import torch


@contextlib.contextmanager
def single_threaded_torch():
    """Run torch on one intra-op thread for the duration.

    Editing and fitting are thousands of tiny ops (batch 2, 17 tokens): thread hand-offs cost
    more than they give, and on cores something else keeps busy two threads were measured
    10-50x slower than one (scripts/benchmark.py prints both).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
