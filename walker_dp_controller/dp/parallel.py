"""Forked worker processes for the DP's embarrassingly parallel parts (tables, per-velocity work).

The jobs' shared inputs (a transition table, the state grid ...) go in
``context``: the workers are forked after it is set, so they read it copy on
write instead of receiving a pickled copy.  Results come back pickled, in
job order.  With one worker (or one job) everything runs in this process.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

_CTX: dict = {}


def default_workers() -> int:
    """Worker processes by default: the machine's cores, at most 2 (the project machine's)."""
    return max(1, min(2, os.cpu_count() or 1))


def _call(job):
    fn, arg = job
    return fn(_CTX["context"], arg)


def fork_map(fn, jobs, context=None, workers: int | None = None) -> list:
    """``[fn(context, job) for job in jobs]``, over ``workers`` forked processes (``fn``: module level)."""
    jobs = list(jobs)
    workers = default_workers() if workers is None else workers
    if workers <= 1 or len(jobs) < 2:
        return [fn(context, j) for j in jobs]
    import multiprocessing as mp
    _CTX["context"] = context
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("fork")) as ex:
            return list(ex.map(_call, [(fn, j) for j in jobs]))
    finally:
        _CTX.clear()
