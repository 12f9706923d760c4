"""Run benchmarks on this tree and on an older revision, alternately, in one run.

Usage::

    python benchmarks/compare_revisions.py --base REV [--bench planar_dp,controllers,...] [--repeat N]

The older revision is checked out into a temporary git worktree; each
benchmark script runs as ``python <tree>/benchmarks/bench_<name>.py`` with
``PYTHONPATH=<tree>``, so that the packages (and the node executables the ROS
benchmark starts) import from that tree.  The runs alternate base, new, base,
new, ... so that a load on the machine hits both alike.  For every output line
that has the same text in both trees apart from its numbers, the table gives
the numbers of the new tree, of the base, and the ratio new / base of each
number that differs.  Benchmarks whose script is missing in a tree are skipped there.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT = ("planar_dp", "controllers", "torso_dp", "roll_dp", "ros", "sweep")
# arguments that keep a comparison run short where a script has a slow baseline of its own
ARGS = {"planar_dp": ["--no-baseline"], "roll_dp": ["--no-baseline"], "torso_dp": ["--no-baseline"],
        "ros": ["--seconds", "20", "--lockstep-seconds", "15"]}
NUM = re.compile(r"[-+]?\d+(?:[.,]\d+)*(?:\.\d+)?(?:e[-+]?\d+)?")


def run_one(tree: Path, name: str, extra) -> str:
    script = tree / "benchmarks" / f"bench_{name}.py"
    if not script.exists():
        return ""
    env = dict(os.environ, PYTHONPATH=str(tree), DP_WALKER_POLICIES=str(tree / "policies"))
    probe = subprocess.run([sys.executable, str(script), "--help"], env=env, capture_output=True, text=True)
    args, wanted = [], list(ARGS.get(name, []))
    for i, a in enumerate(wanted):     # only the options this tree's script has (flag, then its value)
        flag = a if a.startswith("--") else wanted[i - 1]
        if flag in probe.stdout:
            args.append(a)
    r = subprocess.run([sys.executable, str(script), *args, *extra], cwd=tree, env=env,
                       capture_output=True, text=True)
    out = r.stdout
    if r.returncode != 0:
        out += f"\n[exit {r.returncode}] {r.stderr[-2000:]}"
    return out


def shapes(text: str) -> dict:
    """{line with numbers replaced by '#': [numbers as text]} for lines that carry numbers."""
    out = {}
    for line in text.splitlines():
        nums = NUM.findall(line)
        if nums and not line.startswith("#"):
            out.setdefault(NUM.sub("#", line).strip(), nums)
    return out


def ratio(a: str, b: str) -> str:
    try:
        x, y = float(a.replace(",", "")), float(b.replace(",", ""))
    except ValueError:
        return ""
    return f"{x / y:.2f}" if y else ""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="git revision to compare against (e.g. a commit hash)")
    ap.add_argument("--bench", default=",".join(DEFAULT),
                    help=f"comma-separated benchmark names (bench_<name>.py; default {','.join(DEFAULT)})")
    ap.add_argument("--repeat", type=int, default=1, help="alternating runs per tree (default 1)")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.bench.split(",") if n.strip()]
    with tempfile.TemporaryDirectory(prefix="dp_walker_base_") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), args.base],
                       check=True, capture_output=True)
        try:
            for name in names:
                outs = {"base": [], "new": []}
                for _ in range(args.repeat):
                    outs["base"].append(run_one(base, name, []))
                    outs["new"].append(run_one(ROOT, name, []))
                print(f"\n=== bench_{name}: new (this tree) vs base ({args.base}) ===")
                for k in ("base", "new"):
                    print(f"--- {k}, last run ---\n{outs[k][-1].rstrip()}")
                sb, sn = shapes(outs["base"][-1]), shapes(outs["new"][-1])
                common = [s for s in sn if s in sb]
                if common:
                    print("--- side by side (new | base | new/base of each number that differs) ---")
                    for s in common:
                        ratios = [ratio(a, b) for a, b in zip(sn[s], sb[s]) if a != b]
                        print(f"{s[:70]:70s} | {' '.join(sn[s][:4]):>24s} | {' '.join(sb[s][:4]):>24s} | "
                              f"{' '.join(r for r in ratios if r)}")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           capture_output=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
