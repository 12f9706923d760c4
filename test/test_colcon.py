"""The package builds with colcon and its executables run the way ``ros2 run`` finds them.

A copy of the package goes into ``ws/src/dp_walker`` of a temporary
workspace; ``colcon build`` (from the venv, with ``AMENT_PREFIX_PATH`` set to
the venv) installs it.  The executables are then resolved exactly as
``ros2 run dp_walker <exe>`` does: ``get_package_prefix('dp_walker')`` +
``lib/dp_walker/<exe>``, with the install prefix on ``AMENT_PREFIX_PATH`` and
its site-packages on ``PYTHONPATH`` (what ``install/setup.sh`` sets).
ROS_DOMAIN_ID 70 belongs to this file.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ros_procs import Probe, Proc, ros_env
from walker_sim.ros_common import qos_profile

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = pytest.mark.xdist_group("ros")

ROOT = Path(__file__).resolve().parent.parent
SKIP = {".git", ".venv", "build", "install", "log", "bags", "test", "benchmarks", "docs",
        "__pycache__", ".pytest_cache", ".hypothesis", "out"}
DOMAIN = 70


def copy_package(dest: Path) -> None:
    def ignore(directory, names):
        top = Path(directory) == ROOT
        return [n for n in names if n == "__pycache__" or n.endswith(".egg-info")
                or (top and n in SKIP)]
    shutil.copytree(ROOT, dest, ignore=ignore, symlinks=False)


def test_colcon_build_and_run_like_ros2_run(tmp_path, monkeypatch):
    ws = tmp_path / "ws"
    copy_package(ws / "src" / "dp_walker")
    venv = Path(sys.prefix)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv))
    build = subprocess.run([str(venv / "bin" / "colcon"), "build", "--event-handlers",
                            "console_direct-"], cwd=ws, env=env, capture_output=True, text=True,
                           timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    prefix = ws / "install" / "dp_walker"
    site = next((prefix / "lib").glob("python3*/site-packages"))

    # resolve as ros2 run does
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{prefix}{os.pathsep}{venv}")
    from ament_index_python.packages import get_package_prefix
    assert Path(get_package_prefix("dp_walker")) == prefix
    exe_dir = Path(get_package_prefix("dp_walker")) / "lib" / "dp_walker"
    for name in ("walker_sim", "walker_dp_controller", "walker_demo", "walker_record"):
        assert os.access(exe_dir / name, os.X_OK), f"{name} not installed in {exe_dir}"

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_LOG_DIR", str(tmp_path / "ros_log"))
    run_env = ros_env(DOMAIN, tmp_path / "ros_log", {
        "AMENT_PREFIX_PATH": f"{prefix}{os.pathsep}{venv}",
        "PYTHONPATH": os.pathsep.join([str(site)] + [p for p in os.environ.get(
            "PYTHONPATH", "").split(os.pathsep) if p]),
    })
    with Probe(DOMAIN) as probe:
        hips = probe.collect(JointState, "hip_state", qos_profile("hip_state"))
        clocks = probe.collect(Clock, "/clock", qos_profile("/clock"))
        with Proc([exe_dir / "walker_sim"], run_env, tmp_path / "sim.log") as sim, \
                Proc([exe_dir / "walker_dp_controller"], run_env, tmp_path / "ctl.log") as ctl:
            probe.wait_for(lambda: len(hips) >= 50 and len(clocks) >= 50, 60,
                           "walker_sim publishing hip_state and /clock", [sim, ctl])
            probe.wait_for(lambda: "loaded 15 planar policies" in ctl.output(), 30,
                           "the controller loading its policies", [ctl])
            assert sim.stop() == 0, sim.output()
            assert ctl.stop() == 0, ctl.output()
    # the installed controller found the policies installed in the package's share dir
    assert str(prefix / "share" / "dp_walker" / "policies" / "planar") in ctl.output()
    assert list(hips[-1].name) == ["stance_pitch", "hip_pitch", "hip_x", "hip_z"]
    assert "Traceback" not in sim.output() + ctl.output()
