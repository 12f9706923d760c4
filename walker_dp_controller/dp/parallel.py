"""Forked worker processes for the DP's embarrassingly parallel parts (tables, per-velocity work).

The jobs' shared inputs (a transition table, the state grid ...) go in
``context``: the workers are forked after it is set, so they read it copy on
write instead of receiving a pickled copy.  Results come back pickled, in
job order.  With one worker (or one job) everything runs in this process, and
so it does in a daemonic process (a Dask or multiprocessing worker), which may
not have children.
"""
from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor

_CTX: dict = {}


def default_workers() -> int:
    """Worker processes by default: the machine's cores, at most 2 (the project machine's); 1 in a
    daemonic process (a sweep's Dask worker), which may not fork workers of its own."""
    if mp.current_process().daemon:
        return 1
    return max(1, min(2, os.cpu_count() or 1))


def _call(job):
    fn, arg = job
    return fn(_CTX["context"], arg)


def fork_map(fn, jobs, context=None, workers: int | None = None) -> list:
    """``[fn(context, job) for job in jobs]``, over ``workers`` forked processes (``fn``: module level)."""
    jobs = list(jobs)
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(jobs) < 2 or mp.current_process().daemon:
        return [fn(context, j) for j in jobs]
    _CTX["context"] = context
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(_call, [(fn, j) for j in jobs]))
    finally:
        _CTX.clear()
