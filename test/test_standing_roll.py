"""The roll walker cannot stand on its point foot: roll about upright is an unactuated inverted pendulum.

docs/roll_model.md, "Standing": the ankle torque acts on the stance pitch
only, and the point foot takes no roll torque, so the roll angular momentum
about the forward axis, L = I cos^2(theta) rho, obeys dL/dt = m g l cos(theta)
sin(phi) whatever the ankle does.  These tests show it on the model the
simulator runs, and what the controller does with cmd_vel 0 instead.
"""
import math

import numpy as np
import pytest

from walker_dp_controller.modes import WALK, ModeMachine, SpeedDecision
from walker_sim.models import roll
from walker_sim.simulator import RollSimulator, rk4


def _linearised(p, eps=1e-6):
    """A (4 x 4) and B (4 x 1) of x = (theta, omega, phi, rho), u = ankle torque, about upright at rest."""
    def f(x, tau):
        a_th, a_ph = roll.stance_acceleration(x[0], x[2], x[1], x[3], tau, p)
        return np.array([x[1], a_th, x[3], a_ph])
    A = np.stack([(f(e, 0.0) - f(-e, 0.0)) / (2 * eps) for e in np.eye(4) * eps], axis=1)
    B = ((f(np.zeros(4), eps) - f(np.zeros(4), -eps)) / (2 * eps))[:, None]
    return A, B


def test_linearised_roll_is_an_unstable_mode_that_no_action_reaches():
    p = roll.RollParams()
    A, B = _linearised(p)
    w0 = math.sqrt(p.mass * p.gravity * p.leg_length / p.inertia)
    # roll decouples from pitch: phi'' = (m g l / I) phi, eigenvalues +-w0
    np.testing.assert_allclose(A[2:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A[2:, 2:]).real), [-w0, w0], rtol=1e-6)
    assert np.max(np.linalg.eigvals(A).real) == pytest.approx(w0, rel=1e-6)
    # the ankle torque (the only stance action) does not enter roll: the unstable roll mode is
    # uncontrollable (PBH test: [A - w0 I, B] loses rank)
    np.testing.assert_allclose(B[2:], 0.0, atol=1e-9)
    assert np.linalg.matrix_rank(np.hstack([A - w0 * np.eye(4), B]), tol=1e-6) < 4
    # while pitch alone is controllable, as for the planar walker
    assert np.linalg.matrix_rank(np.hstack([B[:2], A[:2, :2] @ B[:2]])) == 2


@pytest.mark.parametrize("law", ["zero", "forward", "back", "pitch_feedback", "bang_bang"])
def test_any_initial_roll_grows_under_every_ankle_torque(law):
    """From 0.01 rad of roll at rest on one foot, every ankle law tried lets the roll grow
    monotonically, as the roll momentum argument says (1 ms RK4 of the simulator's dynamics)."""
    p = roll.RollParams()
    hooks = roll.RollHooks(p)
    torque = {"zero": lambda th, om: 0.0, "forward": lambda th, om: 1.0, "back": lambda th, om: -1.0,
              "pitch_feedback": lambda th, om: max(-1.0, min(1.0, -20.0 * th - 5.0 * om)),
              "bang_bang": lambda th, om: -1.0 if th + om / 3.0 > 0 else 1.0}[law]
    y = (0.0, 0.01, 0.0, 0.0)                       # (theta, phi, omega, rho)
    momentum = [0.0]
    for _ in range(1500):                           # 1.5 s
        tau = torque(y[0], y[2])
        y = rk4(hooks.accel(tau, 0.3, 0.0), y, p.dt)
        L = p.inertia * math.cos(y[0]) ** 2 * y[3]
        assert L >= momentum[-1] - 1e-12            # dL/dt = m g l cos(theta) sin(phi) > 0
        momentum.append(L)
        if abs(y[0]) > 0.6:                         # fell in pitch first: not standing either
            break
    assert y[1] > 0.2 or abs(y[0]) > 0.6


def test_the_roll_simulator_refuses_to_stand():
    with pytest.raises(ValueError, match="not available"):
        RollSimulator().request_stop(0.4, 0.0, lambda *x: 0.0)


def test_cmd_vel_zero_walks_the_roll_walker_at_its_slowest_policy():
    m = ModeMachine(can_stand=roll.RollHooks.can_stand)
    assert m.on_speed(0.0) == SpeedDecision(switch=True, cannot_stand=True) and m.mode == WALK
    assert not m.wants_stopping_step and m.on_top(True) == "policy"
    assert "roll walker cannot stand" in ModeMachine.CANNOT_STAND and "slowest" in ModeMachine.CANNOT_STAND
    # what the node then does with the speed 0: the library's slowest policy (clamped, with a warning)
    from walker_dp_controller.paths import default_policy_dir
    from walker_dp_controller.policy import PolicyLibrary
    from walker_dp_controller.ros_msgs import choose_policy
    lib = PolicyLibrary.load(default_policy_dir("roll"))
    choice = choose_policy(lib, 0.0)
    assert choice.policy.v == min(p.v for p in lib.policies) and choice.warning
