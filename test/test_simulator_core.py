"""The one 1 ms simulator core: every walker runs through it, with only its model's hooks."""
import math

import numpy as np
import pytest

from walker_sim import simulator, walkers
from walker_sim.models import planar, roll, torso
from walker_sim.models.hooks import SimulatorHooks, Touchdown, level_guard
from walker_sim.simulator import (RollSimulator, Simulator, TorsoSimulator, crossing, rk4, simulator_class,
                                  simulator_for)

CORE = (Simulator, TorsoSimulator, RollSimulator)


def test_the_three_walkers_are_the_core_bound_to_their_models_hooks():
    assert (Simulator.hooks_class, TorsoSimulator.hooks_class, RollSimulator.hooks_class) == \
        (planar.PlanarHooks, torso.TorsoHooks, roll.RollHooks)
    for cls in (TorsoSimulator, RollSimulator):
        assert issubclass(cls, Simulator)
        own = {k for k, v in vars(cls).items() if not k.startswith("__")}
        # nothing of their own but the hooks and the named coordinates the core derives from them
        assert own == {"hooks_class", *cls.hooks_class.extra}
        assert all(isinstance(vars(cls)[k], property) for k in cls.hooks_class.extra)
    for name in ("advance", "reset", "set_action", "apply_push", "schedule_push", "hip_state", "run_to_top"):
        assert {getattr(cls, name) for cls in CORE} == {getattr(Simulator, name)}


@pytest.mark.parametrize("body", walkers.bodies())
def test_simulator_for_builds_every_registry_body(body):
    hooks = getattr(next(w for w in walkers.WALKERS.values() if w.body == body).model_module(), "HOOKS")
    sim = simulator_for(body, initial_pitch_rate=0.8)
    assert type(sim) is simulator_class(body) and isinstance(sim, Simulator) and sim.hooks_class is hooks
    assert sim.omega == 0.8 and sim.theta == 0.0 and sim.awaiting_action
    extra = (0.1,) if hooks.action_name else ()
    sim.set_action(0.5, 0.2, *extra)
    ev = sim.run_to_top()
    assert ev.kind == "top" and sim.step == 1 and sim.stance_side == "left"
    assert ev.pitch_rate == sim.last_top_rate > 0.0
    with pytest.raises(ValueError):
        simulator_for("quadruped")


def test_extra_state_by_position_or_initial_keyword():
    a = simulator_for("torso", torso.TorsoParams(), initial_pitch_rate=0.7, initial_torso_angle=0.1)
    b = TorsoSimulator(torso.TorsoParams(), 0.7, 0.1)
    assert (a.psi, a.nu, a.torso_target, a.last_top_torso) == (b.psi, b.nu, b.torso_target, b.last_top_torso) \
        == (0.1, 0.0, 0.1, (0.1, 0.0))
    r = RollSimulator(roll.RollParams(), 0.7, initial_roll=0.1, initial_roll_rate=-0.2)
    assert (r.phi, r.rho, r.last_top_roll, r.step_roll) == (0.1, -0.2, (0.1, -0.2), 0.0)
    r.reset(0.5, 0.05)
    assert (r.omega, r.phi, r.rho) == (0.5, 0.05, 0.0)
    with pytest.raises(TypeError):
        TorsoSimulator(torso_angle=0.1)             # constructor names start with initial_
    with pytest.raises(TypeError):
        TorsoSimulator(terrain=object())            # a terrain must be a Terrain
    with pytest.raises(TypeError):
        Simulator().set_action(0.4, 0.0, 0.1)       # the planar walker has no third action
    with pytest.raises(ValueError, match="the walker with roll"):
        RollSimulator().request_stop(0.4, 0.0, lambda th, om: 0.0)   # the torso stands (test_standing_torso)


def test_rk4_is_fourth_order_on_a_linear_oscillator():
    def acc(y):                                     # theta'' = -theta, x'' = -4 x
        return -y[0], -4.0 * y[1]
    errs = []
    for n in (50, 100):
        h, y = 1.0 / n, (1.0, 1.0, 0.0, 0.0)
        for _ in range(n):
            y = rk4(acc, y, h)
        errs.append(max(abs(y[0] - math.cos(1.0)), abs(y[1] - math.cos(2.0)),
                        abs(y[2] + math.sin(1.0)), abs(y[3] + 2.0 * math.sin(2.0))))
    assert errs[0] / errs[1] == pytest.approx(16.0, rel=0.1)


def test_crossing_is_newton_on_the_rk4_trajectory():
    def acc(y):
        return 1.0, 0.0                             # theta = t^2 / 2 from rest
    y0 = (0.0, 0.0, 0.0, 0.0)
    h = 0.5
    y1 = rk4(acc, y0, h)
    td = level_guard(0.045)                         # theta = 0.045 at t = 0.3
    s, y = crossing(acc, y0, y1, h, td.guard, td.rate)
    assert s == pytest.approx(0.3, abs=1e-13) and y[0] == pytest.approx(0.045, abs=1e-15)
    assert y == rk4(acc, y0, s)


def test_the_planar_hooks_integrate_the_models_stance_accel():
    p = planar.PlanarParams(mass=1.3, leg_length=0.9)
    rng = np.random.default_rng(3)
    for th, tau in rng.uniform([-1.0, -1.0], [1.0, 1.0], (50, 2)):
        acc = planar.PlanarHooks(p).accel(float(tau), 0.3, None)
        assert acc((th, 0.0, 0.3, 0.0)) == (planar.stance_accel(math.sin(th), tau, p), 0.0)
    t = torso.TorsoHooks(torso.TorsoParams()).accel(0.2, 0.3, 0.1)
    y = (0.1, -0.05, 0.8, 0.3)
    ref = torso.stance_acceleration(y[0], y[1], y[2], y[3], 0.2, 0.1)
    np.testing.assert_allclose(t(y), ref, rtol=0, atol=1e-15)
    r = roll.RollHooks(roll.RollParams()).accel(0.2, 0.3, 0.0)
    np.testing.assert_allclose(r(y), roll.stance_acceleration(*y, 0.2), rtol=0, atol=1e-15)


class _SlowPlanarHooks(planar.PlanarHooks):
    """A 'new walker' written only as hooks: the planar walker with a damped stance (for the test)."""

    title = "the damped walker"

    def accel(self, tau, step_angle, action):
        base = super().accel(tau, step_angle, action)

        def acc(y):
            a, b = base(y)
            return a - 0.5 * y[2], b
        return acc


def test_a_new_walker_is_hooks_only():
    cls = type("DampedSimulator", (Simulator,), {"hooks_class": _SlowPlanarHooks})
    fast, slow = Simulator(initial_pitch_rate=1.0), cls(initial_pitch_rate=1.0)
    for sim in (fast, slow):
        sim.set_action(0.4, 0.3)
    ev_fast, ev_slow = fast.run_to_top(), slow.run_to_top()
    assert ev_fast.kind == ev_slow.kind == "top" and ev_slow.pitch_rate < ev_fast.pitch_rate
    assert isinstance(slow.hooks, SimulatorHooks) and isinstance(slow._touchdown(), Touchdown)


def test_the_simulator_imports_no_perturbations_and_no_controller():
    import subprocess
    import sys
    code = ("import sys, walker_sim.simulator as s; "
            "print(any(m == 'walker_sim.perturbations' or m.startswith(('walker_dp_controller', 'rclpy')) "
            "for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    assert simulator.check_push is __import__("walker_sim.perturbations", fromlist=["x"]).check_push


def test_named_coordinates_read_and_write_the_state():
    sim = RollSimulator(roll.RollParams(), 0.5, 0.1, -0.2)
    assert (sim.theta, sim.phi, sim.omega, sim.rho) == sim.y == (0.0, 0.1, 0.5, -0.2)
    sim.omega += 0.25
    sim.rho = 0.3
    assert sim.y == (0.0, 0.1, 0.75, 0.3)
