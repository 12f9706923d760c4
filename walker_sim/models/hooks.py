"""What the 1 ms simulator core needs from a walker model (pure Python, no numpy arrays).

:class:`walker_sim.simulator.Simulator` is one hybrid simulator: one RK4,
one crossing search and one advance loop (phase 1 -> touchdown -> impact ->
phase 2 -> TOP, falls, pushes, standing).  Everything that differs between
walkers is a *hook* of :class:`SimulatorHooks`, implemented in the walker's
model module (``PlanarHooks``, ``TorsoHooks``, ``RollHooks``) and named by
the module's ``HOOKS`` attribute, which the registry
(:mod:`walker_sim.walkers`) finds.

State layout: the core integrates ``y = (theta, x, omega, x_rate)``, the
stance pitch ``theta`` (rad, + forward), one more coordinate ``x`` and their
rates.  ``extra`` names ``x`` and its rate as simulator attributes (the
torso's ``psi, nu``, the roll ``phi, rho``); a walker without one (the planar
walker) leaves ``extra`` empty and ``x`` stays 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple


@dataclass
class HipState:
    """Generalised coordinates and the hip's Cartesian state at one instant."""

    stance_pitch: float        # rad, stance leg from vertical, + forward
    stance_pitch_rate: float   # rad/s
    hip_pitch: float           # rad, swing leg relative to stance (mirror swing)
    hip_pitch_rate: float      # rad/s
    hip_x: float               # m, forward position of the hip
    hip_z: float               # m, height of the hip above the ground
    hip_vx: float              # m/s
    hip_vz: float              # m/s
    foot_x: float              # m, stance foot position
    foot_z: float = 0.0        # m, stance foot height above foothold 0 (terrain; 0 on flat ground)
    hip_pitch_effort: float = 0.0  # N m, torque between the legs (a hip servo on legs with mass; 0 otherwise)


class Touchdown(NamedTuple):
    """The touchdown of the current step.

    ``level`` (rad) is the stance pitch that defines the phase of a push
    (``at_phase * level``; None: no phase pushes); ``guard(y)`` is positive
    while the swing foot is in the air and reaches 0 at touchdown; ``rate(y)``
    is its time derivative (for Newton).  ``exact``: the guard is
    ``theta = level``, so the crossing state has exactly that pitch.
    ``fall``: the reason a step that cannot land falls at its TOP ('' = it lands).
    """

    level: float | None
    guard: Callable | None
    rate: Callable | None
    exact: bool = False
    fall: str = ""


def within(name: str, value, bound: float, unit: str, slack: float = 0.0) -> float:
    """``value`` as a float; ValueError unless it is finite and in [-bound, bound] (+ slack)."""
    if not (math.isfinite(value) and abs(value) <= bound + slack):
        raise ValueError(f"{name} must be in [-{bound}, {bound}] {unit}, got {value!r}")
    return float(value)


def _minus_omega(y):
    return -y[2]


def height_change(sim) -> float:
    """m, from the stance foothold to the one the current step lands on (0 on flat ground).

    The terrain's ``height(k + 1) - height(k)`` for step ``k = sim.step``
    (:class:`walker_sim.perturbations.Terrain`); every walker that takes
    terrain (``SimulatorHooks.terrain``) lands its step ``dh`` above its
    stance foot.
    """
    if sim.terrain is None:
        return 0.0
    return float(sim.terrain.height(sim.step + 1)) - float(sim.terrain.height(sim.step))


def level_guard(level: float) -> Touchdown:
    """Touchdown when the stance pitch reaches ``level`` (the planar and torso walkers)."""
    return Touchdown(level, lambda y: level - y[0], _minus_omega, True)


class SimulatorHooks:
    """The per-walker pieces of the 1 ms simulator; the defaults are a walker without extras.

    One instance is bound to one simulator's parameters ``p``.  Subclasses
    set the class attributes and override what their walker needs.
    """

    params_type = None         # the walker's frozen parameters dataclass (its defaults: the paper's)
    title = "the planar walker"   # for messages
    extra = ()                 # names of the second coordinate and its rate, e.g. ('psi', 'nu')
    top_name = ""              # attribute holding (x, x_rate) at the latest TOP, e.g. 'last_top_torso'
    action_name = ""           # the third action, e.g. 'torso_target' ('' = none)
    lateral_pushes = False     # a lateral push has an effect
    can_stand = False          # request_stop / stand mode (the 1 ms standing law)
    stand_grid = ("stance_pitch", "stance_pitch_rate")   # the standing law's grid axes (stand_law dims)
    terrain = False            # takes uneven ground (walker_sim.perturbations.Terrain)
    reasons = ()               # failure reasons, by code

    def __init__(self, p):
        self.p = p

    # -- state and actions ------------------------------------------------------
    def initial(self) -> tuple:
        """(x, x_rate, third action) at reset, from the walker's reset arguments (validated)."""
        return 0.0, 0.0, None

    def action(self):
        """The third action from set_action's arguments beyond (phi, tau), validated (ValueError)."""
        return None

    def accel(self, tau: float, step_angle: float, action) -> Callable:
        """``acc(y) -> (theta'', x'')`` of the stance dynamics under the step command in force.

        ``tau``: the ankle torque (N m), ``step_angle``: the commanded step
        angle (rad; a hip servo's target, unused by walkers whose swing leg
        is placed at touchdown), ``action``: the third action (None: none).
        """
        raise NotImplementedError

    # -- hybrid dynamics ---------------------------------------------------------
    def touchdown(self, sim) -> Touchdown | str:
        """The touchdown of the current step, or the fall reason of a step that cannot land."""
        raise NotImplementedError

    def impact(self, sim, y, td: Touchdown) -> tuple:
        """(y+, (foot_x, foot_y, foot_z)) after the impact at state ``y`` (the new stance foot)."""
        raise NotImplementedError

    def fell(self, phase: int, y) -> str:
        """The walker's own fall reason at the end of a 1 ms step ('' = none)."""
        return ""

    def fell_at_event(self, y) -> str:
        """The walker's own fall reason at a touchdown or a TOP ('' = none)."""
        return ""

    def fell_after_impact(self, y) -> str:
        """The walker's own fall reason right after an impact, at the new stance state ('' = none)."""
        return ""

    def push(self, y, impulse: float, lateral: float) -> tuple:
        """(y after a horizontal impulse on the hip (N s), delta omega, delta roll rate)."""
        raise NotImplementedError

    def stand_actions(self, law, y) -> tuple:
        """(ankle torque, third action or None to keep it) of the standing law at state ``y``.

        The default is the planar walker's: ``law(theta, omega) -> ankle torque``.
        """
        return law(y[0], y[2]), None

    def stand_limits(self) -> tuple:
        """The bound of each of the standing law's actions (the planar walker's: the ankle torque)."""
        return (self.p.max_ankle_torque,)

    def hip_torque(self, sim) -> float:
        """Hip torque (N m) reported in the hip state."""
        return 0.0

    def hip_state(self, sim) -> HipState:
        raise NotImplementedError
