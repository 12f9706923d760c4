"""Helpers for the walker_record / walker_replay process tests (on top of ``ros_procs``)."""
from __future__ import annotations

import re
import subprocess

from ros_procs import Proc


def matched(proc: Proc, topic: str) -> bool:
    """walker_record logged that its subscription to ``topic`` has a publisher: from then on
    nothing published there is lost to discovery (a message sent before both sides of a
    reliable connection have matched can be)."""
    counts = re.findall(rf"\]: {re.escape(topic)}: (\d+) publisher", proc.output())
    return bool(counts) and int(counts[-1]) > 0


def stop(proc: Proc, sig) -> tuple:
    """Send ``sig``; (exit code, output) once the process is gone."""
    proc.popen.send_signal(sig)
    try:
        rc = proc.wait_exit(60)
    except subprocess.TimeoutExpired:
        proc.stop()
        raise AssertionError(f"{proc.argv[0]} did not stop on {sig!r}:\n{proc.output()[-3000:]}")
    return rc, proc.output()
