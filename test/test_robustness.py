"""Robustness metrics of the planar walker's control laws (walker_dp_controller.analysis.robustness.planar)
and the `walker_dp robustness` report of every walker, written by one scaffold."""
import math
import shutil

import numpy as np
import pytest

from walker_dp_controller.analysis.robustness import core
from walker_dp_controller.analysis.robustness import planar as rb, roll, torso
from walker_dp_controller.cli import main
from walker_dp_controller.analysis.compare import _iterate
from walker_dp_controller.control_laws import LawFactory
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary, file_sha256, write_index
from walker_sim import perturbations as pert

QUICK = rb.RobustnessSpec.quick()


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("planar"))


@pytest.fixture(scope="module")
def laws(lib):
    out = {}
    for kind in ("dp", "lqr"):
        f = LawFactory(lib, kind)
        out[kind] = {p.v: f.law_for(i, 0.0) for i, p in enumerate(lib.policies)}
    return out


def test_rollout_is_the_closed_loop_of_the_step_map(laws):
    law = laws["dp"][2.5]
    xs, fell = _iterate(law.law, 0.2, 40)
    r = rb.rollout(law, [0.2], 40, record=True)
    assert not fell and r.alive[0]
    np.testing.assert_allclose(r.trajectory[0], xs, atol=1e-12)


def test_basin_and_intervals(laws):
    grid, mask = rb.basin(laws["dp"][2.5], laws["dp"][2.5].equilibrium["top_pitch_rate"], QUICK)
    assert grid[0] == 0.0 and grid[-1] == 3.0 and mask.all()  # the DP table converges from anywhere
    # LQR on the slowest policy has a much smaller basin than the table it linearises
    lqr = laws["lqr"][0.5]
    _, m_lqr = rb.basin(lqr, lqr.equilibrium["top_pitch_rate"], QUICK)
    assert m_lqr.mean() < 0.5
    assert rb.intervals(np.arange(6.0), np.array([1, 1, 0, 1, 0, 1], bool)) == [(0, 1), (3, 3), (5, 5)]


def test_push_threshold_is_the_edge_of_recovery(laws):
    law = laws["dp"][2.5]
    x = law.equilibrium["top_pitch_rate"]
    J, why = rb.max_push(law, x, -1, QUICK)
    assert 0.2 < J < QUICK.push_max and why in pert.REASONS + ("not_recovered",)
    res = 4.0 / (QUICK.scan - 1) / (QUICK.refine - 1)
    pushes = -np.linspace(0, J, 25)
    r = rb.rollout(law, np.full(25, x), QUICK.push_steps, push=pushes, push_phase=QUICK.push_phase)
    assert (r.alive & (np.abs(r.final - x) <= QUICK.tol)).all()
    r = rb.rollout(law, [x], QUICK.push_steps, push=-(J + 1.01 * res), push_phase=QUICK.push_phase)
    assert not (r.alive[0] and abs(r.final[0] - x) <= QUICK.tol)


def test_push_threshold_holds_on_the_1ms_simulator(laws):
    law = laws["lqr"][2.5]
    x = law.equilibrium["top_pitch_rate"]
    J, _ = rb.max_push(law, x, -1, QUICK)
    for scale, expect in ((0.97, True), (1.1, False)):
        pz = pert.Perturbations(0, pushes=(pert.Push(-J * scale, at_phase=QUICK.push_phase),))
        rates, why = rb.simulate(law, pz, x, QUICK.push_steps)
        assert bool(not why and abs(rates[-1] - x) <= QUICK.tol) is expect


def test_terrain_threshold_and_its_fall(laws):
    law = laws["dp"][2.5]
    x = law.equilibrium["top_pitch_rate"]
    a, why = rb.max_terrain(law, x, QUICK)
    assert 0.0 < a < pert.clearance(law.equilibrium["step_angle"]) and why in pert.REASONS
    base = rb._terrain(QUICK.seeds, QUICK.terrain_steps)
    r = rb.rollout(law, np.full(QUICK.seeds, x), QUICK.terrain_steps, height_changes=a * base)
    assert r.alive.all()
    # the same ground on the 1 ms simulator (seed 0)
    rates, fall = rb.simulate(law, pert.Perturbations.from_seed(0, terrain_amplitude=a), x, QUICK.terrain_steps)
    assert fall == "" and len(rates) == QUICK.terrain_steps + 1


def test_slow_walking_on_rough_ground_is_limited_by_energy(laws):
    # at v = 0.5 the TOP kinetic energy 1/2 I x*^2 buys a climb of x*^2 / (2 g) = 4 mm only
    law = laws["dp"][0.5]
    x = law.equilibrium["top_pitch_rate"]
    a, why = rb.max_terrain(law, x, QUICK)
    assert a < 2 * x ** 2 / (2 * 9.81) < pert.clearance(law.equilibrium["step_angle"]) / 5
    assert why == "no_top"


def test_mismatch_and_noise_ranges(laws):
    law = laws["dp"][2.5]
    x = law.equilibrium["top_pitch_rate"]
    lo, hi = rb.mismatch_range(law, x, "mass", QUICK)
    assert lo < 1.0 < hi
    r = rb.rollout(law, [x, x], QUICK.mismatch_steps, mass=np.array([lo, hi]))
    assert r.alive.all()
    tmin = rb.mismatch_range(law, x, "torque", QUICK)[0]
    assert 0.0 < tmin < 1.0
    # below the smallest tolerated torque limit the equilibrium torque (0.55 N m) is out of reach
    r = rb.rollout(law, [x], QUICK.mismatch_steps, max_ankle_torque=0.9 * tmin, record=True)
    assert not r.alive[0] or abs(np.mean(r.trajectory[0, -10:]) - x) > QUICK.speed_band * x
    sigma, rms = rb.max_noise(law, x, QUICK)
    assert 0.0 < sigma and (math.isnan(rms) or 0.0 < rms < 1.0)


def test_evaluation_is_deterministic(laws):
    a = rb.evaluate_law(laws["lqr"][5.0], QUICK)
    b = rb.evaluate_law(laws["lqr"][5.0], QUICK)
    assert a == b


def test_noise_enters_the_simulated_loop_only_through_what_the_controller_sees(laws):
    law = laws["dp"][2.5]
    x = law.equilibrium["top_pitch_rate"]
    clean, _ = rb.simulate(law, pert.Perturbations(), x, 8)
    noisy, _ = rb.simulate(law, pert.Perturbations.from_seed(3, noise_sigma=0.2), x, 8)
    again, _ = rb.simulate(law, pert.Perturbations.from_seed(3, noise_sigma=0.2), x, 8)
    np.testing.assert_allclose(clean, x, atol=0.02)
    assert np.abs(noisy - x).max() > 0.02 and np.array_equal(noisy, again)


@pytest.fixture
def small_lib(tmp_path, lib):
    d = tmp_path / "pols"
    d.mkdir()
    src = default_policy_dir("planar")
    pols = []
    for v in (0.5, 5.0):
        p = lib.by_v(v)
        name = f"v{v:05.2f}.npz"
        shutil.copy(src / name, d / name)
        pols.append((p, file_sha256(d / name)))
    write_index(d, pols)
    return d


# coarser still than each Spec.QUICK, for the command-line tests (they test the plumbing, not the numbers)
CLI_QUICK = {rb: dict(basin_points=11, basin_steps=30, push_steps=12, terrain_steps=15, mismatch_steps=15,
                      noise_steps=15, seeds=2, scan=6, refine=4),
             torso: dict(steps=12, basin_rates=6, basin_torso=3, seeds=2, scan=6, refine=4),
             roll: dict(steps=12, basin_stride=4, basin_pitch_rates=6, seeds=2, scan=6, refine=4)}


@pytest.fixture
def coarse_quick(monkeypatch):
    """``--quick`` runs each walker's Spec.quick(), here made coarser (CLI_QUICK)."""
    for m, kw in CLI_QUICK.items():
        monkeypatch.setattr(m.Spec, "QUICK", {**m.Spec.QUICK, **kw})


@pytest.fixture
def scaffold_spy(monkeypatch):
    """Counts the reports and figures written by the scaffold's one writer (core.Report, core.Figures)."""
    calls = {"text": 0, "figures": []}
    text, save = core.Report.text, core.Figures.save

    def spy_text(self, *a, **k):
        calls["text"] += 1
        return text(self, *a, **k)

    def spy_save(self, fig, name, *a, **k):
        calls["figures"].append(name)
        return save(self, fig, name, *a, **k)

    monkeypatch.setattr(core.Report, "text", spy_text)
    monkeypatch.setattr(core.Figures, "save", spy_save)
    return calls


def test_cli_writes_the_report_and_figures(tmp_path, small_lib, capsys, scaffold_spy, coarse_quick):
    out = tmp_path / "docs" / "robustness.md"
    rc = main(["robustness", "--model", "planar", "--policies", str(small_lib), "--out", str(out),
               "--quick", "--quiet", "--controllers", "dp,gain_scheduled"])
    assert rc == 0
    text = out.read_text()
    assert "| 0.5 |" in text and "| 5 |" in text and "gain_scheduled" in text
    assert "lqr" not in text  # only the controllers asked for
    for name in ("basin", "push", "terrain", "mismatch", "noise"):
        png = tmp_path / "docs" / "figures" / f"robustness_{name}.png"
        assert png.stat().st_size > 5000 and f"figures/robustness_{name}.png" in text
    assert "wrote" in capsys.readouterr().out
    # the scaffold's writer made the report and every figure
    assert scaffold_spy["text"] == 1 and len(scaffold_spy["figures"]) == 5


@pytest.mark.parametrize("argv, msg", [
    (["robustness", "--model", "torso", "--controllers", "lqr,pid"], "--controllers"),
    (["robustness", "--model", "biped"], "biped"),
    (["robustness", "--controllers", "dp,mpc"], "--controllers"),
    (["robustness", "--policies", "MISSING"], "cannot load policies"),
])
def test_cli_refuses_bad_input(argv, msg, capsys, tmp_path):
    argv = [str(tmp_path / "missing") if a == "MISSING" else a for a in argv]
    rc = main(argv + ["--out", str(tmp_path / "r.md"), "--quick"])
    assert rc != 0 and msg in capsys.readouterr().err
    assert not (tmp_path / "r.md").exists()


@pytest.mark.slow
@pytest.mark.parametrize("model, figures, words", [
    ("roll", ("robustness_roll_push", "robustness_roll_basin"), ("flat ground", "lateral")),
    # the torso report's own tests are in test_robustness_torso.py; here the held-vertical set,
    # whose figures must not overwrite the torso report's
    ("torso-vertical", ("robustness_torso_vertical_push", "robustness_torso_vertical_basin"),
     ("flat ground", "| 5 |")),
])
def test_cli_writes_the_torso_and_roll_reports(model, figures, words, tmp_path, capsys, scaffold_spy, coarse_quick):
    """walker_dp robustness --model torso|roll on a one-policy library: the DP tables' report and
    its two figures, from the same scaffold writer as the planar report (the linear laws: test_robustness_laws.py)."""
    src = default_policy_dir(model)
    d = tmp_path / "pols"
    d.mkdir()
    pol = PolicyLibrary.load(src).by_v(5.0)
    shutil.copy(src / "v05.00.npz", d / "v05.00.npz")
    write_index(d, [(pol, file_sha256(d / "v05.00.npz"))])
    out = tmp_path / "docs" / f"robustness_{model}.md"
    rc = main(["robustness", "--model", model, "--policies", str(d), "--out", str(out), "--quick",
               "--quiet", "--no-sim-check"])
    assert rc == 0
    text = out.read_text()
    for w in words:
        assert w in text
    for name in figures:
        png = tmp_path / "docs" / "figures" / f"{name}.png"
        assert png.stat().st_size > 5000 and f"figures/{name}.png" in text
    assert f"walker_dp robustness --model {model} --quick" in text
    assert "wrote" in capsys.readouterr().out
    assert scaffold_spy["text"] == 1 and scaffold_spy["figures"] == [f"{name}.png" for name in figures]
