"""`walker_dp sweep` for the torso, roll and leg-mass walkers: the shipped tiny specs end to end through
the CLI (sweep with 1 worker, then sweep-report), the walkers' own metric columns and values, and
their settings' errors.

The three sweeps (sweeps/torso_tiny.yaml, sweeps/roll_tiny.yaml, sweeps/leg_mass_tiny.yaml: 2 cells x
3 velocities each on coarse grids) run as three `walker_dp sweep` processes at once, once for the module.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")
pytest.importorskip("distributed")

from walker_dp_controller import sweep  # noqa: E402
from walker_dp_controller.sweep import SweepError  # noqa: E402

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
WALKER_DP = Path(sys.executable).with_name("walker_dp")
SPECS = {"torso": ROOT / "sweeps" / "torso_tiny.yaml", "roll": ROOT / "sweeps" / "roll_tiny.yaml",
         "leg_mass": ROOT / "sweeps" / "leg_mass_tiny.yaml"}
ENV = dict(os.environ, MPLBACKEND="Agg")


def run_both(commands: dict, timeout: float) -> dict:
    """{model: stdout} of one walker_dp command per model, run at the same time (each must exit 0)."""
    procs = {m: subprocess.Popen([str(WALKER_DP), *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True, env=ENV) for m, cmd in commands.items()}
    out = {}
    try:
        for m, p in procs.items():
            stdout, stderr = p.communicate(timeout=timeout)
            assert p.returncode == 0, stderr
            out[m] = stdout
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    return out


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """{model: (out dir, sweep stdout, report stdout)}: the tiny sweeps and their reports, via the CLI."""
    base = tmp_path_factory.mktemp("walker_sweeps")
    ran = run_both({m: ["sweep", "--model", m, "--spec", str(spec), "--out", str(base / m), "--workers", "1",
                        "--quiet"] for m, spec in SPECS.items()}, timeout=420)
    reports = run_both({m: ["sweep-report", str(base / m)] for m in SPECS}, timeout=120)
    return {m: (base / m, ran[m], reports[m]) for m in SPECS}


def rows_of(out_dir):
    rows = sweep.read_results(out_dir / sweep.RESULTS_NAME)
    by_cell = {}
    for r in rows:
        by_cell.setdefault(int(r["cell_index"]), []).append(r)
    return rows, by_cell


def num(r, k):
    return float(r[k])


def check_common(model, out_dir, sweep_stdout, report_stdout):
    """What holds for every walker: the header, finite equilibria, the speed ordering, no falls at
    the paper's weights, the energy definition, the settle and falls columns, the report."""
    spec = sweep.load_spec(SPECS[model])
    m = sweep.get_model(model)
    header = (out_dir / sweep.RESULTS_NAME).read_text().splitlines()[0].split(",")
    assert header == m.columns()
    assert '"cells": 2' in sweep_stdout.splitlines()[-1]
    rows, by_cell = rows_of(out_dir)
    assert len(rows) == 2 * len(spec["velocities"])
    states = ["top_" + n for n in m.walker.state_names]
    for cell_rows in by_cell.values():
        assert [num(r, "v") for r in cell_rows] == spec["velocities"]
        for r in cell_rows:
            assert r["fell_from_standing"] == "0"
            for k in (*states, "forward_speed", *m.walker.action_names, "step_time", "spectral_radius",
                      "cycle_amplitude", "energy_per_metre"):
                assert math.isfinite(num(r, k)), (k, r[k])
            assert 0.2 < num(r, "top_pitch_rate") < 3.0 and 0.2 < num(r, "step_time") < 1.5
            assert 0.0 < num(r, "step_angle") < 1.0 and abs(num(r, "ankle_torque")) <= 1.0 + 1e-12
            # the equilibrium's speed is its step length over its step time: 2 l sin(phi/2) where the
            # swing foot lands at the step angle, the landed step where a hip servo lags it (leg_mass)
            phi, T = num(r, "step_angle"), num(r, "step_time")
            if "cost_speed" in r:
                assert num(r, "cost_speed") == pytest.approx(2 * math.sin(phi / 2) / T, rel=1e-9)
                assert num(r, "forward_speed") == pytest.approx(num(r, "step_length") / T, rel=1e-9)
                assert 0.95 * num(r, "cost_speed") < num(r, "forward_speed") < num(r, "cost_speed")
            else:
                assert num(r, "forward_speed") == pytest.approx(2 * math.sin(phi / 2) / T, rel=1e-9)
            assert num(r, "energy_per_metre") == pytest.approx(abs(num(r, "ankle_torque")) * phi
                                                               / (2 * math.sin(phi / 2)))
            # on a cycle exactly when the walk's last TOP rates spread over more than the tolerance
            assert int(r["on_cycle"]) == int(num(r, "cycle_amplitude") > sweep.CYCLE_TOL)
            assert int(r["stable"]) == int(num(r, "spectral_radius") < 1.0)
            assert int(r["schedule_segments"]) == spec["schedule"]["velocities"].count(num(r, "v"))
        speeds = [num(r, "forward_speed") for r in cell_rows]
        assert all(b > a for a, b in zip(speeds, speeds[1:])), speeds     # a faster v walks faster
        c = cell_rows[0]
        assert num(c, "speed_range") == pytest.approx(max(speeds) - min(speeds), abs=1e-12)
        assert c["policies_on_cycle"] == str(sum(int(r["on_cycle"]) for r in cell_rows))
        assert num(c, "settle_steps_penalised") >= len(spec["schedule"]["velocities"])
        assert num(c, "schedule_energy_per_metre") > 0
        assert num(c, "schedule_distance") > 0.5 * spec["schedule"]["hold"] * len(spec["schedule"]["velocities"])
    paper = [cr for cr in by_cell.values() if all(num(cr[0], k) == x for k, x in m.defaults().items()
                                                   if m.settings[k].group in ("weights", "params"))]
    assert len(paper) == 1 and paper[0][0]["falls"] == "0" and paper[0][0]["schedule_fell"] == "0"
    # the report: the paper's cell, the walker's own columns, the figures
    assert "(paper)" in report_stdout and f"Sweep summary: {model} walker" in report_stdout
    for _, head in m.report_columns:
        assert f" {head} |" in report_stdout
    for f in ("sweep_fronts.png", "sweep_maps.png", "sweep_speeds.png"):
        assert (out_dir / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return by_cell


def test_torso_sweep_end_to_end(swept):
    by_cell = check_common("torso", *swept["torso"])
    for cell_rows in by_cell.values():
        for r in cell_rows:
            # the servo holds the torso near its target at TOP; the target is on the action range
            assert num(r, "top_torso_angle") == pytest.approx(num(r, "torso_target"), abs=0.02)
            assert -0.2 - 1e-9 <= num(r, "torso_target") <= 0.5 + 1e-9
        assert num(cell_rows[0], "torso_target_max") == max(num(r, "torso_target") for r in cell_rows)
    lean = {num(cr[0], "torso"): num(cr[0], "torso_target_max") for cr in by_cell.values()}
    fast = {num(cr[0], "torso"): num(cr[-1], "forward_speed") for cr in by_cell.values()}
    # a heavier torso weight leans less at speed, and does not walk faster
    assert lean[400.0] < lean[100.0] and fast[400.0] <= fast[100.0]
    assert all(num(r, "torso_target") > 0 for r in by_cell[0][1:])   # the paper's weights lean into speed


def test_roll_sweep_end_to_end(swept):
    by_cell = check_common("roll", *swept["roll"])
    for cell_rows in by_cell.values():
        for r in cell_rows:
            # the fixed point is upright with no lateral step (mirror symmetry); roll is regulated
            assert num(r, "top_roll") == 0.0 and num(r, "top_roll_rate") == 0.0
            assert abs(num(r, "step_roll")) < 1e-9
            assert num(r, "roll_spectral_radius") <= num(r, "spectral_radius") + 1e-12
            assert num(r, "roll_spectral_radius") < 1.0
        assert num(cell_rows[0], "roll_spectral_radius_max") == max(num(r, "roll_spectral_radius")
                                                                    for r in cell_rows)
    top = {num(cr[0], "swing"): num(cr[0], "speed_max") for cr in by_cell.values()}
    assert top[0.5] > top[1.0]    # a lighter swing penalty lets the fastest policy step faster


def test_leg_mass_sweep_end_to_end(swept):
    by_cell = check_common("leg_mass", *swept["leg_mass"])
    for cell_rows in by_cell.values():
        for r in cell_rows:
            # the swing leg at TOP is on the table's state range, and the servo does work
            assert 0.0 <= num(r, "top_swing_angle") <= 0.9 and 0.0 <= num(r, "top_swing_rate") <= 3.0
            assert num(r, "hip_work_per_m") > 0.0
        assert num(cell_rows[0], "hip_work_per_m_max") == max(num(r, "hip_work_per_m") for r in cell_rows)
    rows = {num(cr[0], "leg_mass"): cr for cr in by_cell.values()}
    # a heavier leg is swung by the same servo gain more slowly: it is still swinging at the fast TOP
    assert num(rows[0.2][-1], "top_swing_rate") > num(rows[0.1][-1], "top_swing_rate") + 0.2


def test_bad_setting_name_exits_2_with_the_reason(tmp_path):
    raw = yaml.safe_load(SPECS["roll"].read_text())
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**raw, "axes": {"torso": [50.0, 100.0]}}))
    p = subprocess.run([str(WALKER_DP), "sweep", "--model", "roll", "--spec", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "does not enter the roll cost (eq. 4)" in p.stderr
    assert not (tmp_path / "o").exists()
    # the planar walker's name for the pitch-rate grid: the error lists this walker's settings
    with pytest.raises(SweepError, match="unknown axis 'n_states' for model roll; settings: .*n_pitch_rates"):
        sweep.normalise_spec({**raw, "axes": {"n_states": [11, 21]}})


TORSO = yaml.safe_load(SPECS["torso"].read_text())
ROLL = yaml.safe_load(SPECS["roll"].read_text())
VERTICAL = {**TORSO, "model": "torso-vertical",
            "fixed": {k: v for k, v in TORSO["fixed"].items() if k != "torso_target_step"}}


@pytest.mark.parametrize("raw, message", [
    (VERTICAL, "axis 'torso': torso-vertical holds the torso target at 0, so the torso term of eq. \\(5\\) is 0"),
    ({**TORSO, "model": "torso-vertical", "axes": {"torque": [10.0]}}, "fixed setting 'torso_target_step': "
                                                                       "torso-vertical holds"),
    ({**TORSO, "fixed": {**TORSO["fixed"], "torque_step": 0.3}}, "does not divide its range 2"),
    ({**TORSO, "fixed": {**TORSO["fixed"], "torso_state_step": 0.15}}, "0, the upright torso, must be on"),
    ({**TORSO, "fixed": {**TORSO["fixed"], "step_angle_max": 1.0}}, "step_angle_max < 1 rad"),
    ({**TORSO, "axes": {"torso": [-1.0]}}, "out of range"),
    ({**TORSO, "fixed": {**TORSO["fixed"], "refine_levels": 1.5}}, "must be an integer"),
    ({**ROLL, "fixed": {**ROLL["fixed"], "roll_step": 0.1}}, "roll_step = 0.1 does not divide its range 0.25"),
    ({**ROLL, "fixed": {**ROLL["fixed"], "torque_step": 0.75}}, "torque_step = 0.75 does not divide"),
    ({**ROLL, "axes": {"step_roll_limit": [0.0]}}, "out of range"),
])
def test_walker_settings_are_checked(raw, message):
    with pytest.raises(SweepError, match=message):
        sweep.normalise_spec(raw)


def test_torso_and_roll_models_defaults_and_schedules():
    from walker_dp_controller.analysis.compare import LONG_HOLD
    from walker_dp_controller.closed_loop import FIG6_SCHEDULE
    from walker_dp_controller.problems import module_of
    assert list(sweep.SWEEP_MODELS) == ["planar", "torso", "torso-vertical", "roll", "leg_mass"]
    for name in ("torso", "torso-vertical", "roll"):
        m = sweep.get_model(name)
        d = m.defaults()
        base = module_of(name).problem(name)
        # the defaults are the walker's default problem: the paper's weights and model, the shipped grid
        assert (d["torque"], d["swing"], d["velocity"]) == (10.0, 1.0, 10.0)
        assert d["n_pitch_rates"] == base.grid.n_pitch_rates and d["leg_length"] == base.params.leg_length
        assert m.make(d) == base
        # no schedule in the spec: the walker's own (Fig. 6's speeds, 8 s each, as `walker_dp compare`)
        raw = {k: v for k, v in {"torso": TORSO, "torso-vertical": VERTICAL, "roll": ROLL}[name].items()
               if k != "schedule"}
        s = sweep.normalise_spec({**raw, "velocities": sorted(set(FIG6_SCHEDULE)), "axes": {"torque": [10.0]}})
        assert s["schedule"] == {"velocities": list(FIG6_SCHEDULE), "hold": LONG_HOLD}
    assert sweep.get_model("torso").defaults()["torso"] == 100.0
    assert "torso" not in sweep.get_model("torso-vertical").settings
    assert "torso" not in sweep.get_model("roll").settings and "step_roll_limit" in sweep.get_model("roll").settings
    # the planar columns are those of every walker with its one state and two actions
    assert sweep.get_model("planar").metric("equilibria").velocity_columns == (
        "fell_from_standing", "top_pitch_rate", "forward_speed", "step_angle", "ankle_torque", "step_time",
        "stable", "energy_per_metre")
