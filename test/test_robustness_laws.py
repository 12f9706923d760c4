"""walker_dp robustness --controllers on the torso and roll walkers: the linear laws in their reports.

One command-line run per walker on a two-policy library (v = 1 and 5), with a
protocol coarser still than ``--quick`` (the tests check the plumbing and the
laws' properties, not the numbers): every controller's laws run in the same
batched loops, so the run costs about what the DP tables alone cost.
"""
import contextlib
import io
import math
import shutil

import pytest

from walker_dp_controller.analysis import robustness
from walker_dp_controller.analysis.robustness import roll, torso
from walker_dp_controller.cli import main
from walker_dp_controller.cli_support import CliError
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary, file_sha256, write_index

#: ``--quick`` made coarser for these runs (step counts small: each step is one batched step-map call).
TINY = {torso: dict(steps=4, basin_rates=4, basin_torso=3, seeds=2, scan=4, refine=3, mass_range=(0.9, 1.1),
                    leg_range=(0.95, 1.05), terrain_steps=2),
        roll: dict(steps=5, settle=2, basin_stride=4, basin_pitch_rates=4, seeds=2, scan=4, refine=3,
                   terrain_steps=2)}
#: The controllers asked for: the torso a subset (dp, lqr), the roll walker all three.
KINDS = {"torso": ("dp", "lqr"), "roll": ("dp", "gain_scheduled", "lqr")}
MODULE = {"torso": torso, "roll": roll}


def _spec(model):
    m = MODULE[model]
    return m.Spec(**{**m.Spec.QUICK, **TINY[m]})


def _two_policies(model, d):
    src = default_policy_dir(model)
    lib = PolicyLibrary.load(src)
    d.mkdir()
    pols = []
    for v in (1.0, 5.0):
        name = f"v{v:05.2f}.npz"
        shutil.copy(src / name, d / name)
        pols.append((lib.by_v(v), file_sha256(d / name)))
    write_index(d, pols)
    return d


@pytest.fixture(scope="module", params=["torso", "roll"])
def run(request, tmp_path_factory):
    """(model, exit code, report text, the results the report was written from, stdout, output dir)."""
    model = request.param
    m = MODULE[model]
    tmp = tmp_path_factory.mktemp(model)
    pols = _two_policies(model, tmp / "pols")
    out = tmp / "docs" / f"robustness_{model}.md"
    seen = {}
    fmt = m.format_report

    def spy(results, *a, **k):
        seen["results"] = results
        return fmt(results, *a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(m.Spec, "QUICK", {**m.Spec.QUICK, **TINY[m]})
        mp.setattr(m, "format_report", spy)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):      # a module fixture: no capsys
            rc = main(["robustness", "--model", model, "--policies", str(pols), "--out", str(out), "--quick",
                       "--quiet", "--controllers", ",".join(KINDS[model])])
    return model, rc, out.read_text() if out.exists() else "", seen.get("results"), buf.getvalue(), out.parent


@pytest.mark.slow
def test_cli_exits_0_and_writes_the_report_and_figures(run):
    model, rc, text, results, stdout, docs = run
    assert rc == 0 and "wrote" in stdout
    kinds = KINDS[model]
    assert f"walker_dp robustness --model {model} --controllers {','.join(kinds)} --quick" in text
    for name in ("push", "basin"):
        png = docs / "figures" / f"robustness_{model}_{name}.png"
        assert png.read_bytes()[:4] == b"\x89PNG" and f"figures/robustness_{model}_{name}.png" in text
    assert list(results) == list(kinds) and all(len(rows) == 2 for rows in results.values())


@pytest.mark.slow
def test_the_report_has_a_section_per_controller_type(run):
    model, _, text, results, _, _ = run
    kinds = KINDS[model]
    assert "## Summary (over all speeds)" in text and "Controllers: `dp` = the shipped DP tables" in text
    for kind in kinds:
        assert text.count(f"\n| {kind} |") == 1                        # its row of the summary
        for title in ("Basin of attraction", "Findings", "Seeded random terrain (1 ms simulator)"):
            assert f"## {title} (`{kind}`)" in text
        # each controller's own numbers in its sections: its rows' equilibrium rates, by speed
        section = text.split(f"## Basin of attraction (`{kind}`)")[1].split("## ")[0]
        assert "| 1 |" in section and "| 5 |" in section
    assert ("gain_scheduled" in text) == ("gain_scheduled" in kinds)   # only the controllers asked for
    assert "## Basin of attraction\n" not in text and "## Findings\n" not in text


@pytest.mark.slow
def test_the_linear_laws_basin_contains_their_equilibrium(run):
    model, _, _, results, _, _ = run
    for kind in KINDS[model]:
        for r in results[kind]:
            assert r.at_equilibrium, (kind, r.v)
            assert r.basin_fraction > 0.0
            if model == "roll":       # the grid's (roll 0, roll rate 0) node at w* is x* itself: in the basin
                i, j = r.basin_rolls.index(0.0), r.basin_roll_rates.index(0.0)
                assert r.basin_map[i][j]
            else:                     # the fixed point of the law's own loop, next to the DP's stored one
                assert abs(r.x_star[0] - r.x_star_dp[0]) < 0.05
    # the linear laws are what ran: some metric differs from the tables'
    key = {"torso": lambda r: (r.basin_count, r.push_forward, r.push_backward, r.noise, r.torque_limit, r.x_star),
           "roll": lambda r: (r.basin_pitch_mask, r.push_forward.value, r.push_backward.value, r.noise.value,
                              r.mass, r.leg_length, r.torque_limit.value)}[model]
    assert [key(r) for r in results["lqr"]] != [key(r) for r in results["dp"]]


@pytest.mark.slow
def test_a_laws_thresholds_are_finite_and_within_the_scan_range(run):
    model, _, _, results, _, _ = run
    spec = _spec(model)

    def within(x, lo, hi):
        return math.isfinite(x) and min(lo, hi) - 1e-12 <= x <= max(lo, hi) + 1e-12

    for kind in KINDS[model]:
        for r in results[kind]:
            if model == "torso":
                scans = [(r.push_forward, 0, spec.push_max), (r.push_backward, 0, spec.push_max),
                         (r.noise, 0, spec.noise_max), (r.torque_limit, 0, 1)]
            else:
                scans = [(r.push_forward.value, 0, spec.push_max), (r.push_backward.value, 0, spec.push_max),
                         (r.push_lateral.value, 0, spec.lateral_max), (r.noise.value, 0, spec.noise_max),
                         (r.roll_noise.value, 0, spec.roll_noise_max), (r.torque_limit.value, 0, 1)]
            scans += [(r.mass[0], spec.mass_range[0], 1), (r.mass[1], 1, spec.mass_range[1]),
                      (r.leg_length[0], spec.leg_range[0], 1), (r.leg_length[1], 1, spec.leg_range[1])]
            for x, lo, hi in scans:
                assert within(x, lo, hi), (kind, r.v, x, lo, hi)
            assert r.terrain_walk is not None and r.terrain_walk.steps[0] is not None


@pytest.mark.slow
def test_the_dp_tables_alone_keep_the_dp_report(run):
    """The DP rows alone (the default ``--controllers``) give the DP tables' report: no per-controller sections."""
    model, _, _, results, _, _ = run
    m = MODULE[model]
    spec = _spec(model)
    text = m.format_report({"dp": results["dp"]}, spec, 1.0, "x")
    assert text == m.format_report(results["dp"], spec, 1.0, "x")
    assert "`dp`)" not in text and "## Summary" not in text and "Controllers:" not in text
    assert "## Basin of attraction\n" in text and "## Findings\n" in text


def test_every_walker_takes_every_controller_type():
    """The one parser of --controllers: any subset of the controller types, for every walker; others refused."""
    for model in ("planar", "torso", "torso-vertical", "roll"):
        m = robustness.metrics_module(model)
        assert robustness._controllers(model, m, "lqr,dp") == ["lqr", "dp"]
        assert robustness._controllers(model, m, None) == list(m.CONTROLLERS)
        with pytest.raises(CliError, match="comma-separated subset"):
            robustness._controllers(model, m, "dp,dp")
