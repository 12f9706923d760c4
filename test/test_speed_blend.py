"""Any commanded speed: blending the two neighbouring policies (beyond the paper)."""
import numpy as np
import pytest

from walker_dp_controller.problems.planar import planar_equilibrium
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary


@pytest.fixture(scope="module")
def lib():
    return PolicyLibrary.load(default_policy_dir("planar"))


def test_blend_reproduces_library_policies_at_their_speeds(lib):
    for p in lib.policies[::4]:
        b = lib.blend(p.equilibrium["forward_speed"])
        for x in (0.0, 0.7, 1.9):
            assert b.action(x) == pytest.approx(p.action(x), abs=1e-9)


def test_blend_clamps_outside_the_range(lib):
    lo, hi = lib.speed_range
    assert lib.blend(lo - 5).action(1.0) == lib.policies[0].action(1.0)
    assert lib.blend(hi + 5).action(1.0) == lib.policies[-1].action(1.0)
    with pytest.raises(ValueError):
        lib.blend(float("nan"))


@pytest.mark.slow
def test_twenty_intermediate_speeds_are_reached_within_3_percent(lib):
    lo, hi = lib.speed_range
    speeds = np.linspace(lo, hi, 22)[1:-1]  # 20 speeds, none a library speed
    assert not np.any(np.isclose(speeds[:, None], lib.speeds[None, :], atol=1e-3))
    for s in speeds:
        eq = planar_equilibrium(lib.blend(s))
        assert eq["forward_speed"] == pytest.approx(s, rel=0.03), s


def _all_ordered_pairs(n):
    """A walk through 0..n-1 that takes every ordered pair (i, j), i != j, once (Euler circuit)."""
    out = {i: [j for j in range(n) if j != i] for i in range(n)}
    stack, circuit = [0], []
    while stack:
        v = stack[-1]
        if out[v]:
            stack.append(out[v].pop())
        else:
            circuit.append(stack.pop())
    return circuit[::-1]


@pytest.mark.slow
def test_transitions_between_any_two_speeds_never_fall(lib):
    from walker_dp_controller.analysis.compare import speed_transitions
    lo, hi = lib.speed_range
    speeds = list(np.linspace(lo, hi, 22)[1:-1])
    walk = _all_ordered_pairs(len(speeds))
    assert len(walk) == len(speeds) * (len(speeds) - 1) + 1
    rows, fell = speed_transitions(lib, [speeds[i] for i in walk], hold_steps=20)
    assert not fell and len(rows) == len(walk)
    assert all(r["steps_to_settle"] is not None for r in rows[1:])


@pytest.mark.slow
@pytest.mark.parametrize("model", ["torso", "torso-vertical", "roll", "leg_mass"])
def test_blend_tracks_speeds_between_the_policies_of_every_walker(model):
    """speed_mode blend on the walker's own equilibrium: within 3 % of the command on the step map
    and in the 1 ms simulator (the hip's speed once settled), at speeds that are no policy's."""
    from walker_dp_controller.analysis.compare import simulated_speed
    from walker_dp_controller.control_laws import LawFactory
    lib = PolicyLibrary.load(default_policy_dir(model))
    factory = LawFactory(lib, "dp", "blend")
    lo, hi = lib.speed_range
    speeds = np.linspace(lo, hi, 8)[[1, 4, 6]]   # [1]: roll's linear weight alone misses it by 3.7 %
    assert not np.any(np.isclose(speeds[:, None], lib.speeds[None, :], atol=1e-3))
    for s in speeds:
        law = factory.law_for(0, s)
        assert law.law.lo is not law.law.hi and 0 < law.law.weight < 1
        assert law.equilibrium["forward_speed"] == pytest.approx(s, rel=0.03), s
        assert law.equilibrium["stable"]
        row, run = simulated_speed(law, model, hold=12.0)
        assert not run.fell and row["steps_to_settle"] is not None, (s, row)
        assert row["mean_forward_speed"] == pytest.approx(s, rel=0.03), (s, row)


def test_blend_weight_is_corrected_where_the_linear_weight_misses(monkeypatch):
    """blend_for_speed: the regula falsi moves the weight until the equilibrium speed is within tol."""
    from walker_dp_controller.control_laws import blend_for_speed
    from walker_dp_controller.problems import get_problem
    lib = PolicyLibrary.load(default_policy_dir("planar"))
    s = 0.5 * (lib.speeds[3] + lib.speeds[4])
    linear = lib.blend(s)
    loose, eq_loose = blend_for_speed(lib, s, tol=0.5)
    assert loose.weight == linear.weight and eq_loose == get_problem("planar").equilibrium(linear)
    tight, eq = blend_for_speed(lib, s, tol=1e-4, max_corrections=8)
    assert eq["forward_speed"] == pytest.approx(s, rel=1e-4)
    assert abs(eq["forward_speed"] - s) < abs(eq_loose["forward_speed"] - s)
