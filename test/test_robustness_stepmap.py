"""The generic step-map robustness metrics (analysis.robustness.stepmap) on the walker with leg mass."""
import dataclasses

import numpy as np
import pytest

from walker_dp_controller.analysis import robustness
from walker_dp_controller.analysis.robustness import stepmap as sm
from walker_dp_controller.analysis.robustness.core import controller_laws
from walker_dp_controller.cli_support import load_library
from walker_dp_controller.policy import PolicyLibrary

pytestmark = pytest.mark.slow

MODEL = "leg_mass"
# one policy, tiny scans: each metric's properties hold per policy (the library is the report's, make robustness)
SPEC = dataclasses.replace(sm.Spec.quick(), steps=4, seeds=1, scan=4, refine=3, sim_check=True, sim_check_v=(2.5,))


@pytest.fixture(scope="module")
def run():
    lib = PolicyLibrary([load_library(MODEL).by_v(2.5)])
    laws = controller_laws(lib, ["dp"])
    return laws, sm.evaluate_laws(laws, lib.policies, SPEC)


def test_the_walker_is_dispatched_to_the_generic_metrics_by_its_problem_module():
    assert robustness.metrics_module(MODEL) is sm
    assert robustness.report_stem(MODEL) == "robustness_leg_mass"


def test_thresholds_are_in_their_scan_ranges_and_the_pushes_agree_with_the_1ms_simulator(run):
    laws, res = run
    (r,) = res["dp"]
    x, _ = sm._Walker(MODEL).problem.fixed_point(laws["dp"][0].equilibrium)
    assert r.x_star == pytest.approx(tuple(x)) and len(r.x_star) == 3
    for t, hi in ((r.push_forward, SPEC.push_max), (r.push_backward, SPEC.push_max), (r.noise, SPEC.noise_max)):
        assert 0.0 < t.value <= hi
        assert (t.fail is None) == (t.fails_by == "beyond scan")
        assert t.fail is None or t.value < t.fail
    assert 0.0 <= r.torque_limit.value < 1.0
    assert r.mass[0] <= 1.0 <= r.mass[1] and r.leg_length[0] <= 1.0 <= r.leg_length[1]
    # the scan's push limit recovers and its first failing push does not, on the 1 ms simulator too
    assert r.sim_checks and all(c[1] == c[2] for c in r.sim_checks), r.sim_checks


def test_a_saturated_torque_limit_and_a_far_mismatch_fail(run):
    """What the thresholds rest on: the loop walks at x* with nothing changed, and falls or loses the
    speed with no ankle torque at all and with the legs twice as long."""
    laws, _ = run
    w = sm._Walker(MODEL)
    law = laws["dp"][0]
    x = np.array([w.problem.fixed_point(law.equilibrium)[0]])
    nominal = w.loop([law], [0], x, 4)
    assert nominal.alive.all() and np.allclose(nominal.final, x, atol=1e-4)
    stalled = w.loop([law], [0], x, 4, torque_limit=[0.0])
    held = sm.holds_speed(stalled.alive, stalled.states[..., 0], x[:, 0], SPEC.speed_band)
    assert not held[0]
    long = w.loop([law], [0], x, 4, params=w.scaled("leg_length", 2.0))
    assert not sm.holds_speed(long.alive, long.states[..., 0], x[:, 0], SPEC.speed_band)[0]


def test_the_report_says_terrain_is_refused(run, tmp_path):
    _, res = run
    text = sm.format_report(res, SPEC, 1.0, "walker_dp robustness --model leg_mass --quick", "robustness_leg_mass")
    assert "Terrain: refused" in text and "## Largest push recovered" in text
    assert text.count("| 2.5 |") == 3
    written = sm.write_figures(res, SPEC, tmp_path, "robustness_leg_mass")
    assert [p.name for p in written] == ["robustness_leg_mass_push.png", "robustness_leg_mass_mismatch.png"]
