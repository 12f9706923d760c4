"""Sweep throughput on Dask: cells per minute with 1 and 2 workers, as a ratio.

Both runs happen in this process, one after the other, on embedded
LocalClusters of worker processes (one thread each), on the same sweep: a
4 x 4 grid of cost weights x 4 velocities on the coarse test grid (each cell
is 4 DP solves, their equilibria and a 20 s closed-loop schedule).  Cluster
start-up and the workers' first imports are excluded: each cluster runs one
warm-up task before the clock starts.  Every run starts from an empty output
directory, so each worker builds its own transition table once.  The runs
are interleaved (1, 2, 1, 2 workers) and the fastest of each counts, so that
a burst of other load on the shared machine does not land on one side only.

The ratio is bounded by the cores free for the workers (2 here, shared with
whatever else runs), by the scheduler's own work, and by cells that do not
split evenly over the workers.
"""
from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time

from walker_dp_controller import sweep

SPEC = {
    "model": "planar",
    "velocities": [0.75, 1.0, 2.5, 5.0],
    "schedule": {"velocities": [1.0, 2.5, 0.75, 5.0, 1.0], "hold": 4.0},
    "fixed": {"n_states": 31, "step_angle_step": 0.05, "torque_step": 0.25},
    "axes": {"torque": [2.5, 5.0, 10.0, 20.0], "swing": [0.5, 1.0, 2.0, 4.0]},
}


def _warm(x):
    import walker_dp_controller.sweep  # noqa: F401  (imports numpy, scipy and the model)
    from walker_dp_controller import closed_loop, design, problems  # noqa: F401
    return x


def throughput(spec, n_workers: int) -> dict:
    client, cluster = sweep.make_client(n_workers=n_workers)   # the embedded cluster `walker_dp sweep` runs
    with cluster, client:
        client.wait_for_workers(n_workers, timeout=120)
        client.gather(client.map(_warm, range(n_workers), pure=False))
        with tempfile.TemporaryDirectory(prefix="bench_sweep_") as out:
            t0 = time.perf_counter()
            res = sweep.run_sweep(spec, out, client=client, progress=False, log=lambda *a: None)
            secs = time.perf_counter() - t0
    return {"workers": n_workers, "cells": res["computed"], "seconds": secs,
            "cells_per_minute": 60.0 * res["computed"] / secs}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", help="a sweep spec YAML instead of the built-in 16-cell sweep")
    ap.add_argument("--repeat", type=int, default=2,
                    help="runs per worker count, interleaved 1, 2, 1, 2, ...; the fastest counts (default 2)")
    args = ap.parse_args(argv)
    spec = sweep.load_spec(args.spec) if args.spec else sweep.normalise_spec(SPEC)
    n_cells = len(sweep.expand_cells(spec))
    print(f"# sweep throughput on Dask ({platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, {time.strftime('%Y-%m-%d')})")
    print(f"sweep: {n_cells} cells x {len(spec['velocities'])} velocities, "
          f"grid {spec['fixed'].get('n_states', 301)} states")
    load0 = os.getloadavg()[0]
    runs = [throughput(spec, n) for _ in range(max(1, args.repeat)) for n in (1, 2)]
    load1 = os.getloadavg()[0]
    for r in runs:
        print(f"  run: {r['workers']} worker(s), {r['cells']} cells in {r['seconds']:6.2f} s")
    rows = [max((r for r in runs if r["workers"] == n), key=lambda r: r["cells_per_minute"]) for n in (1, 2)]
    for r in rows:
        print(f"{r['workers']} worker(s), fastest run: {r['cells']} cells in {r['seconds']:6.2f} s "
              f"= {r['cells_per_minute']:6.1f} cells/min")
    ratio = rows[1]["cells_per_minute"] / rows[0]["cells_per_minute"]
    print(f"speed-up 2 workers / 1 worker: x{ratio:.2f} (ideal x2.00 on 2 free cores; "
          f"1-min load average {load0:.2f} before, {load1:.2f} after: other load takes cores from the workers)")
    return rows, ratio


if __name__ == "__main__":
    main()
