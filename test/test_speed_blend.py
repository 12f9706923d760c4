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


def test_transitions_between_any_two_speeds_never_fall(lib):
    from walker_dp_controller.analysis.compare import speed_transitions
    lo, hi = lib.speed_range
    speeds = list(np.linspace(lo, hi, 22)[1:-1])
    walk = _all_ordered_pairs(len(speeds))
    assert len(walk) == len(speeds) * (len(speeds) - 1) + 1
    rows, fell = speed_transitions(lib, [speeds[i] for i in walk], hold_steps=20)
    assert not fell and len(rows) == len(walk)
    assert all(r["steps_to_settle"] is not None for r in rows[1:])
