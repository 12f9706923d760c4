"""The shipped torso policies, the paper's Section V claims on them, CLI pieces and the closed loop."""
import json
import math

import numpy as np
import pytest

from walker_sim import walkers
from walker_sim.models import torso
from walker_dp_controller.analysis.torso import torso_use
from walker_dp_controller.cli_support import load_library
from walker_dp_controller.closed_loop import run_schedule
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import INDEX_NAME
from walker_dp_controller.problems import torso as tp
from walker_dp_controller.problems.base import PLANAR_KEYS
from walker_dp_controller.problems import module_of
from walker_dp_controller.problems.torso import VELOCITIES, TorsoGridSpec, clip_action


@pytest.fixture(scope="module")
def libs():
    return load_library("torso"), load_library("torso-vertical")


def test_shipped_directories_are_complete_and_small():
    total = 0
    for model in walkers.walkers_of_body("torso"):
        d = default_policy_dir(model)
        assert d.name == model.replace("-", "_")
        index = json.loads((d / INDEX_NAME).read_text())
        assert index["model"] == model
        assert [e["v"] for e in index["policies"]] == sorted(VELOCITIES)
        total += sum(f.stat().st_size for f in d.iterdir())
    assert total < 500_000


def test_policies_were_made_at_the_stated_resolution(libs):
    for lib in libs:
        for p in lib.policies:
            assert p.metadata["grid"] == TorsoGridSpec().to_dict()
            assert p.metadata["weights"]["torso"] == 100.0
            assert p.state_names == ("pitch_rate", "torso_angle")
            assert p.equilibrium["converged"]


def _rows(lib):
    return [tp.equilibrium_row(p) for p in sorted(lib.policies, key=lambda p: p.v)]


def test_equilibria_rows_have_the_planar_keys_and_torso_angle(libs):
    for lib in libs:
        rows = _rows(lib)
        assert len(rows) == len(VELOCITIES)
        for r in rows:
            assert set(r) == {"v", *PLANAR_KEYS, "torso_angle"}
            assert 0 < r["top_pitch_rate"] < 3 and 0 < r["step_angle"] < 1 and abs(r["ankle_torque"]) <= 1
            assert r["forward_speed"] == pytest.approx(2 * math.sin(r["step_angle"] / 2) / r["step_time"])
    assert all(r["torso_angle"] == 0.0 for r in _rows(libs[1]))


def test_stored_equilibria_are_fixed_points_of_the_step_map(libs):
    for lib in libs:
        pols = lib.policies
        x = np.array([[p.equilibrium["top_pitch_rate"], p.equilibrium["top_torso_state"]] for p in pols])
        acts = np.array([clip_action(p.action(*xi)) for p, xi in zip(pols, x)])
        r = torso.step_map(x[:, 0], x[:, 1], acts[:, 0], acts[:, 1], acts[:, 2])
        np.testing.assert_allclose(r.next_pitch_rate, x[:, 0], atol=1e-6)
        np.testing.assert_allclose(r.next_torso_angle, x[:, 1], atol=1e-6)


def _by_v(lib, key, vmax=10.0):
    ps = sorted((p for p in lib.policies if p.v <= vmax + 1e-9), key=lambda p: p.v)
    return np.array([p.equilibrium[key] for p in ps])


def test_claim_torso_walks_faster(libs):
    """Paper: max TOP pitch rate 2.3 (torso used) vs 2.0 (held vertical)."""
    wt, wv = _by_v(libs[0], "top_pitch_rate"), _by_v(libs[1], "top_pitch_rate")
    assert wt.max() > wv.max() + 0.2
    assert np.all(np.diff(wt) > 0) and np.all(np.diff(wv) > 0)


def test_claim_torso_leans_further_forward_with_speed(libs):
    psi = _by_v(libs[0], "torso_angle")
    assert np.all(np.diff(psi) >= -1e-9) and psi[-1] > psi[0] + 0.2


def test_claim_fall_of_step_angle_is_reduced(libs):
    pt, pv = _by_v(libs[0], "step_angle"), _by_v(libs[1], "step_angle")
    assert pt.max() - pt[-1] < 0.5 * (pv.max() - pv[-1])


def test_stepmap_json_contract():
    out = tp.stepmap_json({"pitch_rate": 1.0, "torso_angle": 0.1},
                                 {"step_angle": 0.6, "ankle_torque": 0.5, "torso_target": 0.1})
    assert set(out) == {"next_state", "step_time", "fell", "reason"}
    assert set(out["next_state"]) == {"pitch_rate", "torso_angle", "torso_rate"}
    assert out["fell"] is False and out["reason"] == "ok"
    assert 0.8 < out["next_state"]["pitch_rate"] < 1.3 and abs(out["next_state"]["torso_angle"] - 0.1) < 0.01
    fell = tp.stepmap_json({"pitch_rate": 0.0, "torso_angle": 0.0},
                                  {"step_angle": 0.5, "ankle_torque": -0.5, "torso_target": 0.0})
    assert fell["fell"] is True and fell["reason"] == "fell_back" and fell["next_state"]["pitch_rate"] is None
    bad = tp.stepmap_json({"pitch_rate": 1.0, "torso_angle": 0.0},
                                 {"step_angle": 0.5, "ankle_torque": 0.0, "torso_target": 3.0})
    assert bad["reason"] == "invalid"


def test_models_are_listed_once():
    assert walkers.names() == ("planar", "torso", "torso-vertical", "roll", "leg_mass")
    assert tp.VARIANTS == ("torso", "torso-vertical")
    assert {module_of(m) for m in tp.VARIANTS} == {tp}


def test_closed_loop_from_standing_reaches_the_equilibrium_and_uses_the_torso(libs):
    run = run_schedule(libs[0], (5.0, 1.0), hold=5.0)
    assert not run.fell
    eq5 = libs[0].by_v(5.0).equilibrium
    first = run.top_time < 5.0
    assert abs(run.top_pitch_rate[first][-1] - eq5["top_pitch_rate"]) < 0.02
    assert abs(run.top_torso_angle[first][-1] - eq5["torso_angle"]) < 0.02
    use = torso_use(run)
    assert use["range"] > 0.1 and use["steps"] == run.top_time.size
