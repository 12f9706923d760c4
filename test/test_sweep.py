"""The Dask sweep (walker_dp sweep): same results on any cluster, survives a killed
worker, resumes without redoing finished cells; spec errors; the report.

The sweep is sweeps/tiny.yaml: 3 x 3 cost weights x 4 velocities on a coarse
grid.  External clusters are a `dask scheduler` and two `dask worker`
processes on 127.0.0.1 (free ports, via a scheduler file); every process
started here is ended in a finally, by its pid.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")
pytest.importorskip("distributed")

from walker_dp_controller import sweep  # noqa: E402
from walker_dp_controller.demo import stop_process  # noqa: E402
from walker_dp_controller.sweep import SweepError  # noqa: E402
from walker_dp_controller.problems import module_of  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "sweeps" / "tiny.yaml"
DASK = Path(sys.executable).with_name("dask")
WALKER_DP = Path(sys.executable).with_name("walker_dp")
N_CELLS = 9
N_VEL = 4


def quiet(*_a, **_k):
    pass


@pytest.fixture(scope="module")
def spec():
    return sweep.load_spec(TINY)


@pytest.fixture(scope="module")
def baseline(spec, tmp_path_factory):
    """The tiny sweep on the embedded LocalCluster (2 worker processes)."""
    out = tmp_path_factory.mktemp("embedded")
    res = sweep.run_sweep(spec, out, n_workers=2, progress=False, log=quiet)
    assert res["computed"] == N_CELLS and res["skipped"] == 0
    return out


@contextmanager
def external_cluster(tmp_path, n_workers=2):
    """A scheduler and ``n_workers`` nanny-less workers as separate processes on loopback."""
    from distributed import Client
    sched_file = tmp_path / "scheduler.json"
    procs = []
    env = dict(os.environ)
    client = None
    try:
        procs.append(subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.exists():
            assert procs[0].poll() is None, "dask scheduler exited"
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.1)
        for i in range(n_workers):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True))
        client = Client(scheduler_file=str(sched_file), timeout="30s")
        client.wait_for_workers(n_workers, timeout=60)
        yield client, procs
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            stop_process(p)


# --- spec ---------------------------------------------------------------------

BASE = {"model": "planar", "velocities": [1.0, 2.5], "schedule": {"velocities": [1.0, 2.5], "hold": 3.0},
        "fixed": {"n_states": 31, "step_angle_step": 0.05, "torque_step": 0.25},
        "axes": {"torque": [5.0, 10.0]}}


@pytest.mark.parametrize("change, message", [
    ({"model": "hexapod"}, "cannot be swept"),
    ({"velocities": [1.0, -2.0]}, "positive"),
    ({"velocities": "fast"}, "non-empty list"),
    ({"schedule": {"velocities": [1.0, 5.0]}}, "not among the cell velocities"),
    ({"axes": {"torso": [1, 2]}}, "does not enter the planar cost"),
    ({"axes": {"torgue": [1, 2]}}, "unknown axis 'torgue'"),
    ({"axes": {"mass": [1.0, -1.0]}}, "out of range"),
    ({"fixed": {"n_states": 31.5}}, "must be an integer"),
    ({"fixed": {"n_states": 31, "torque_step": 0.3}}, "does not divide its range"),
    ({"axes": {"n_states": [31]}}, "both fixed and an axis"),
    ({"axes": {"swing": [1.0, 1.0]}}, "repeats"),
    ({"solver": {"discount": 1.5}}, "discount"),
    ({"colour": "red"}, "unknown spec key"),
])
def test_bad_spec_is_refused_with_a_clear_message(change, message):
    raw = {**BASE, **change}
    with pytest.raises(SweepError, match=message):
        sweep.normalise_spec(raw)


def test_sweepable_models_come_from_the_walker_registry():
    from walker_sim import walkers
    assert list(sweep.SWEEP_MODELS) == [w for w in walkers.names() if hasattr(module_of(w), "sweep_model")]
    assert "planar" in sweep.SWEEP_MODELS and sweep.get_model("planar").name == "planar"
    for name in walkers.names():   # a registered walker without a sweep is refused like an unknown model
        if name not in sweep.SWEEP_MODELS:
            with pytest.raises(SweepError, match=f"model '{name}' cannot be swept in this build"):
                sweep.normalise_spec({**BASE, "model": name})
    no_model = {k: v for k, v in BASE.items() if k != "model"}
    assert sweep.normalise_spec(no_model)["model"] == next(iter(sweep.SWEEP_MODELS)) == "planar"
    # the model's settings are built from the walker's model and problem modules
    walker = walkers.get("planar")
    problem = sweep.get_model("planar").make(sweep.get_model("planar").defaults())
    assert isinstance(problem, module_of(walker.name).PlanarProblem)
    assert problem.params == walker.model_module().PlanarParams()


def test_spec_defaults_and_cells(spec):
    cells = sweep.expand_cells(spec)
    assert len(cells) == N_CELLS and len({c["cell_id"] for c in cells}) == N_CELLS
    # unswept settings take the paper's values; the fixed grid is applied
    assert all(c["values"]["velocity"] == 10.0 and c["values"]["mass"] == 1.0 for c in cells)
    assert {c["values"]["n_states"] for c in cells} == {31}
    assert sorted({(c["values"]["torque"], c["values"]["swing"]) for c in cells}) == sorted(
        (t, s) for t in (5.0, 10.0, 20.0) for s in (0.5, 1.0, 2.0))


@pytest.mark.slow
def test_cli_sweep_and_report(tmp_path):
    """`walker_dp sweep` then `walker_dp sweep-report`, as a user runs them."""
    spec_path = tmp_path / "two.yaml"
    spec_path.write_text(yaml.safe_dump(BASE))
    out = tmp_path / "two"
    p = subprocess.run([str(WALKER_DP), "sweep", "--model", "planar", "--spec", str(spec_path), "--out", str(out),
                        "--workers", "1", "--quiet"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Dask dashboard: http://127.0.0.1:" in p.stdout
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    assert summary["cells"] == 2 and summary["computed"] == 2
    assert len(sweep.read_results(out / sweep.RESULTS_NAME)) == 2 * len(BASE["velocities"])
    p = subprocess.run([str(WALKER_DP), "sweep-report", str(out)], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    assert p.returncode == 0, p.stderr
    assert "torque=10 (paper)" in p.stdout and (out / "sweep_fronts.png").is_file()


def test_cli_bad_spec_exits_nonzero(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**BASE, "axes": {"torso": [1.0]}}))
    p = subprocess.run([str(WALKER_DP), "sweep", "--spec", str(bad), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "does not enter the planar cost" in p.stderr
    p = subprocess.run([str(WALKER_DP), "sweep-report", str(tmp_path / "nothing")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not a sweep directory" in p.stderr


# --- metrics --------------------------------------------------------------------

@pytest.mark.slow
def test_results_are_real_metrics(baseline, spec):
    rows = sweep.read_results(baseline / sweep.RESULTS_NAME)
    assert len(rows) == N_CELLS * N_VEL
    by_cell = {}
    for r in rows:
        by_cell.setdefault(r["cell_index"], []).append(r)
    for cell_rows in by_cell.values():
        assert [float(r["v"]) for r in cell_rows] == spec["velocities"]
        speeds = [float(r["forward_speed"]) for r in cell_rows]
        # a larger design v never walks slower, and the range is what the rows say
        assert all(b >= a - 1e-9 for a, b in zip(speeds, speeds[1:]))
        assert float(cell_rows[0]["speed_range"]) == pytest.approx(max(speeds) - min(speeds), abs=1e-12)
        for r in cell_rows:
            phi, tau = float(r["step_angle"]), float(r["ankle_torque"])
            # energy per metre at the equilibrium: |tau| * phi over the step length 2 l sin(phi / 2)
            assert float(r["energy_per_metre"]) == pytest.approx(abs(tau) * phi / (2 * math.sin(phi / 2)))
            assert r["falls"] == "0" and int(r["schedule_segments"]) == spec["schedule"]["velocities"].count(
                float(r["v"]))
        assert float(cell_rows[0]["schedule_energy_per_metre"]) > 0
        assert float(cell_rows[0]["schedule_distance"]) > 5.0  # 20 s of walking
    # a heavier torque weight buys less ankle work per metre in steady walking at v = 5
    e5 = {(float(r["torque"]), float(r["swing"])): float(r["energy_per_metre"]) for r in rows
          if float(r["v"]) == 5.0}
    assert e5[(20.0, 1.0)] < e5[(5.0, 1.0)]


def test_energy_per_metre_definition():
    # two steps of phi = 0.5 rad at tau = 0.4 N m and one of phi = 0.3 at tau = -0.2, legs of 1 m
    phi, tau = [0.5, 0.5, 0.3], [0.4, 0.4, -0.2]
    work = 0.4 * 0.5 * 2 + 0.2 * 0.3
    dist = 2 * 2 * math.sin(0.25) + 2 * math.sin(0.15)
    assert sweep.energy_per_metre(phi, tau, 1.0) == pytest.approx(work / dist)
    assert math.isnan(sweep.energy_per_metre([], [], 1.0))


# --- the engine -------------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """One external cluster for the module: the identity test uses it, then the kill test kills a worker."""
    with external_cluster(tmp_path_factory.mktemp("cluster")) as got:
        yield got


@pytest.mark.slow
def test_external_cluster_gives_identical_results(baseline, spec, cluster, tmp_path):
    client, procs = cluster
    out = tmp_path / "external"
    res = sweep.run_sweep(spec, out, scheduler=client.scheduler.address, progress=False, log=quiet)
    assert res["computed"] == N_CELLS
    # both worker processes took part
    pids = {int(r["worker_pid"]) for r in sweep.read_results(out / sweep.TIMINGS_NAME)}
    assert pids == {p.pid for p in procs[1:]}
    assert (out / sweep.RESULTS_NAME).read_bytes() == (baseline / sweep.RESULTS_NAME).read_bytes()


@pytest.mark.slow
def test_worker_killed_mid_sweep_still_completes_identically(baseline, spec, cluster, tmp_path):
    client, procs = cluster
    worker_pids = client.run(os.getpid)           # address -> pid
    assert len(worker_pids) == 2 and set(worker_pids.values()) <= {p.pid for p in procs[1:]}
    state = {}

    def kill_a_busy_worker(_res, n_done, _total):
        if state:
            return
        busy = [a for a, keys in client.processing().items() if keys]
        if busy:
            state["pid"] = worker_pids[busy[0]]
            state["done_at_kill"] = n_done
            os.kill(state["pid"], signal.SIGKILL)

    out = tmp_path / "killed"
    res = sweep.run_sweep(spec, out, scheduler=client.scheduler.address, progress=False, log=quiet,
                          on_cell=kill_a_busy_worker)
    killed = next(p for p in procs if p.pid == state["pid"])
    assert killed.wait(timeout=10) == -signal.SIGKILL
    assert state["done_at_kill"] < N_CELLS and res["computed"] == N_CELLS
    assert len(client.scheduler_info()["workers"]) == 1
    assert (out / sweep.RESULTS_NAME).read_bytes() == (baseline / sweep.RESULTS_NAME).read_bytes()


class Interrupt(Exception):
    pass


@pytest.mark.slow
def test_interrupted_sweep_resumes_without_redoing_cells(baseline, spec, tmp_path):
    out = tmp_path / "resumed"

    def stop_after_four(_res, n_done, _total):
        if n_done >= 4:
            raise Interrupt()

    from distributed import Client, LocalCluster
    # resuming is the same on any cluster: an in-process threaded one starts fastest
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address="127.0.0.1:0") as lc, \
            Client(lc) as client:
        with pytest.raises(Interrupt):
            sweep.run_sweep(spec, out, client=client, progress=False, log=quiet, on_cell=stop_after_four)
        first = {r["cell_id"] for r in sweep.read_results(out / sweep.RESULTS_NAME)}
        assert len(first) == 4
        # a crash while writing: the last cell's rows are cut short, so that cell must be redone
        lines = (out / sweep.RESULTS_NAME).read_text().splitlines(keepends=True)
        cut = lines[-1].split(",")[0]
        (out / sweep.RESULTS_NAME).write_text("".join(lines[:-2]) + lines[-2][:20])
        res = sweep.run_sweep(spec, out, client=client, progress=False, log=quiet)
    assert res["skipped"] == 3 and res["computed"] == N_CELLS - 3
    runs = [r["cell_id"] for r in sweep.read_results(out / sweep.TIMINGS_NAME)]
    assert len(runs) == 4 + N_CELLS - 3 and runs.count(cut) == 2
    assert all(runs.count(c) == 1 for c in first - {cut})
    assert (out / sweep.RESULTS_NAME).read_bytes() == (baseline / sweep.RESULTS_NAME).read_bytes()
    # a finished sweep reruns nothing; another spec in the same directory is refused
    assert sweep.run_sweep(spec, out, progress=False, log=quiet)["computed"] == 0
    other = sweep.normalise_spec({**BASE})
    with pytest.raises(SweepError, match="different spec"):
        sweep.run_sweep(other, out, progress=False, log=quiet)


# --- report -------------------------------------------------------------------------

@pytest.mark.slow
def test_sweep_report_figures_and_summary(baseline, tmp_path):
    from walker_dp_controller import sweep_report
    res = sweep_report.write_report(baseline, tmp_path)
    names = sorted(Path(f).name for f in res["figures"])
    assert names == ["sweep_fronts.png", "sweep_maps.png", "sweep_speeds.png"]
    for f in res["figures"]:
        assert Path(f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and Path(f).stat().st_size > 20_000
    text = Path(res["markdown"]).read_text()
    assert "## The paper's weights" in text and "(paper)" in text and "Non-dominated cells" in text
    spec, cells = sweep_report.load_cells(baseline)
    front = sweep_report.pareto(cells)
    assert front and all(not any(sweep_report.dominates(o, c) for o in cells if sweep_report.feasible(o))
                         for c in front)
    paper = sweep_report.paper_cells(spec, cells)
    assert len(paper) == 1 and paper[0]["torque"] == 10.0 and paper[0]["swing"] == 1.0


def test_push_metric_from_the_robustness_tools(spec):
    """Optional metric `push`: the largest hip push recovered (walker_dp_controller.analysis.robustness)."""
    import walker_dp_controller.analysis.robustness.planar  # noqa: F401  (the metric reads it)
    raw = yaml.safe_load(TINY.read_text())
    raw["metrics"] = ["equilibria", "settle", "energy", "falls", "push"]
    raw["axes"] = {"torque": [10.0]}
    s = sweep.normalise_spec(raw)
    cols = sweep.get_model("planar").columns(s["metrics"])
    assert cols[-2:] == ["push_forward_min", "push_backward_min"]
    rows = sweep.evaluate_cell(sweep.expand_cells(s)[0])["rows"]
    back = [r["push_backward"] for r in rows]
    fwd = [r["push_forward"] for r in rows]
    assert all(b > 0 for b in back) and all(f > 0 for f in fwd)
    # a faster walker carries more momentum into a backward push: it recovers a larger one
    assert back[-1] > 2 * back[0]
    assert rows[0]["push_backward_min"] == min(back) and rows[0]["push_forward_min"] == min(fwd)
    with pytest.raises(SweepError, match="unknown metric 'grace'"):
        sweep.normalise_spec({**raw, "metrics": ["grace"]})
