"""Per-message cost of writing a bag: this tree's ``BagWriter`` beside an older revision's.

Each round runs one child process per writer (the revisions alternating) that
writes ``--messages`` JointState messages of 116 B (two topics, the recorder's
way: ``write_many`` in batches of ``--batch``, and one ``write`` per message)
into a fresh bag and reports the CPU time per message, and the memory the
writer keeps per finished chunk for the summary (tracemalloc, four topics
per chunk, about what a walker's chunk holds).  It also times
``mcap.writer.Writer.add_message`` alone into memory: the library's floor,
whatever code sits around it.  An older revision's ``walker_sim/bag`` is
taken with ``git archive REV`` into a temporary folder (the tree is not
touched); a revision whose writer has no ``write_many`` is timed with
``write`` in a loop.  Best of ``--rounds`` per writer.

Usage: ``python benchmarks/bench_bag.py [--rev 098b684 [--rev HEAD ...]] [--messages 100000]
[--rounds 3]``.
A benchmark prints; it asserts nothing.
"""
from __future__ import annotations

import argparse
import datetime
import io
import json
import os
import platform
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000


def payloads() -> list:
    sys.path.insert(0, str(ROOT / "test"))
    from bag_msgs import joint_state_cdr
    return [joint_state_cdr(i) for i in range(1000)]


def child(n: int, batch: int, workdir: Path) -> dict:
    """Runs in the child process, with the tree to measure first on sys.path."""
    from walker_sim.bag import BagWriter, read_bag
    data = payloads()
    out = {}
    for mode in ("write_many", "write"):
        with BagWriter(workdir / mode) as w:
            ids = [w.add_topic("/hip_state", "sensor_msgs/msg/JointState"),
                   w.add_topic("/other", "sensor_msgs/msg/JointState")]
            rows = [(data[i % 1000], T0 + i * 1000, T0 + i * 1000 - 7, i) for i in range(n)]
            many = getattr(w, "write_many", None)
            t = time.process_time()
            if mode == "write_many" and many is not None:
                for k in range(0, n, batch):
                    many(ids[(k // batch) % 2], rows[k:k + batch])
            else:
                write = w.write
                for k, (d, log, pub, seq) in enumerate(rows):
                    write(ids[(k // batch) % 2], d, log, pub, seq)
            w.flush()
            out[mode] = (time.process_time() - t) / n * 1e6
    from mcap.writer import Writer
    mem = Writer(io.BytesIO(), chunk_size=32 * 1024)
    mem.start(profile="ros2")
    cid = mem.register_channel("/hip_state", "cdr", mem.register_schema("x", "ros2msg", b""))
    add = mem.add_message
    t = time.process_time()
    for d, log, pub, seq in rows:
        add(cid, log, d, pub, seq)
    out["add_message alone"] = (time.process_time() - t) / n * 1e6
    # what the writer keeps per finished chunk for the summary (four topics in each chunk)
    import tracemalloc
    with BagWriter(workdir / "memory", chunk_size=4096) as w:
        ids = [w.add_topic(f"/t{k}", "sensor_msgs/msg/JointState") for k in range(4)]
        rows = [(ids[i % 4], data[i % 1000], T0 + i * 1000) for i in range(27_000)]
        tracemalloc.start()
        before = tracemalloc.get_traced_memory()[0]
        for cid, d, log in rows:
            w.write(cid, d, log)
        w.flush()
        grown = tracemalloc.get_traced_memory()[0] - before
        tracemalloc.stop()
        out["bytes per chunk"] = grown / read_bag(w.mcap_path)[1].chunks
    return out


def archive(rev: str, dest: Path) -> Path:
    """``walker_sim/__init__.py`` and ``walker_sim/bag`` of ``rev`` under ``dest``."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev,
                           "walker_sim/__init__.py", "walker_sim/bag"],
                          check=True, capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def run_child(tree: Path, n: int, batch: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as tmp:
        env = dict(os.environ, PYTHONPATH=f"{tree}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
        res = subprocess.run([sys.executable, __file__, "--child", tmp, "--messages", str(n),
                              "--batch", str(batch)], env=env, check=True, capture_output=True,
                             text=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rev", action="append", metavar="REV",
                    help="an older revision to time beside this tree (repeatable; default 098b684)")
    ap.add_argument("--messages", type=int, default=100_000)
    ap.add_argument("--batch", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", metavar="DIR", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.messages, args.batch, Path(args.child))))
        return 0
    with tempfile.TemporaryDirectory(prefix="bench_bag_rev_") as old:
        trees = {rev: archive(rev, Path(old) / rev) for rev in args.rev or ["098b684"]}
        trees["this tree"] = ROOT
        best: dict = {name: {} for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                for mode, us in run_child(tree, args.messages, args.batch).items():
                    best[name][mode] = min(us, best[name].get(mode, us))
    print(f"bag write cost: {datetime.date.today()}, {platform.node()}, {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.1f}; {args.messages} JointState messages, CPU us per "
          f"message, best of {args.rounds}")
    print(f"{'writer':12s} {'write_many/' + str(args.batch):>14s} {'write':>8s} "
          f"{'add_message alone':>18s} {'kept per chunk':>15s}")
    for name, b in best.items():
        print(f"{name:12s} {b['write_many']:14.2f} {b['write']:8.2f} {b['add_message alone']:18.2f}"
              f" {b['bytes per chunk']:13.0f} B")
    return 0


if __name__ == "__main__":
    sys.exit(main())
