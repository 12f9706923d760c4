"""The control law the controller node applies for a speed command (pure, no ROS), for every walker.

``controller_type`` picks the family and ``speed_mode`` how a speed maps onto it:

=================  ===========================================================
controller_type    law
=================  ===========================================================
``dp``             the DP policy tables (the paper)
``gain_scheduled``  linear laws fitted to the tables around each equilibrium
``lqr``            discrete LQR on the linearised return map at each equilibrium
=================  ===========================================================

``speed_mode`` ``nearest`` uses the policy whose equilibrium speed is closest;
``blend`` (``dp`` only) mixes the two bracketing policies so that any speed in
the library's range is tracked (:func:`blend_for_speed`).  The walker's own
problem (:mod:`.problems`) supplies the equilibria and the linearisation.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .linear_laws import LinearLibrary
from .policy import BlendedPolicy
from .problems import get_problem

CONTROLLER_TYPES = ("dp", "gain_scheduled", "lqr")
SPEED_MODES = ("nearest", "blend")
#: The blend's weight is corrected when its equilibrium speed is off the command by more than this.
BLEND_TOLERANCE = 0.015


@dataclass
class ActiveLaw:
    """What the node needs: ``lookup(state) -> {action: value}``, ``v`` and ``equilibrium``."""

    law: object
    v: float
    equilibrium: dict
    model: str = "planar"
    action_names: tuple = field(default=("step_angle", "ankle_torque"))

    def lookup(self, state):
        return self.law.lookup(state)

    def action(self, *state) -> tuple:
        return self.law.action(*state)


def blend_for_speed(library, speed: float, problem=None, tol: float = BLEND_TOLERANCE, max_corrections: int = 3):
    """(blended policy, its equilibrium) whose equilibrium forward speed tracks ``speed`` (m/s).

    :meth:`PolicyLibrary.blend`'s weight is linear in speed; where the
    equilibrium's forward speed misses ``speed`` by more than ``tol``
    (relative), the weight is corrected by regula falsi between the two
    bracketing policies (their equilibrium speeds are the ends), at most
    ``max_corrections`` times.  Each equilibrium is the walker's own
    (:meth:`Problem.equilibrium_near`, started from the weighted mean of the
    neighbours' equilibria).
    """
    problem = problem or get_problem(library.model)
    b = library.blend(speed)

    def solve(b):
        lo, hi, w = b.lo.equilibrium, b.hi.equilibrium, b.weight
        guess = {k: (1 - w) * lo[k] + w * hi[k] for k in lo if isinstance(lo[k], float) and k in hi}
        return problem.equilibrium_near(b, guess)

    eq = solve(b)
    if b.lo is b.hi:
        return b, eq
    ends = [(0.0, b.lo.equilibrium["forward_speed"]), (1.0, b.hi.equilibrium["forward_speed"])]
    for _ in range(max_corrections):
        got = eq["forward_speed"]
        if abs(got / speed - 1.0) <= tol:
            break
        ends[int(got > speed)] = (b.weight, got)      # keep the bracket around the command
        (w0, s0), (w1, s1) = ends
        if not s0 < speed < s1:
            break
        b = BlendedPolicy(b.lo, b.hi, w0 + (speed - s0) * (w1 - w0) / (s1 - s0), b.speed)
        eq = solve(b)
    return b, eq


class LawFactory:
    """Builds the active law for a (clamped) speed; linear laws are fitted once, at start."""

    def __init__(self, library, controller_type: str = "dp", speed_mode: str = "nearest"):
        if controller_type not in CONTROLLER_TYPES:
            raise ValueError(f"controller_type {controller_type!r} is not one of {', '.join(CONTROLLER_TYPES)}")
        if speed_mode not in SPEED_MODES:
            raise ValueError(f"speed_mode {speed_mode!r} is not one of {', '.join(SPEED_MODES)}")
        if speed_mode == "blend" and controller_type != "dp":
            raise ValueError("speed_mode 'blend' is only available with controller_type 'dp'")
        self.library = library
        self.controller_type = controller_type
        self.speed_mode = speed_mode
        self.problem = get_problem(library.model)
        self._linear = None if controller_type == "dp" else LinearLibrary(library, controller_type, self.problem)

    def law_for(self, index: int, speed: float) -> ActiveLaw:
        """The law for library policy ``index`` (the nearest) or, when blending, for ``speed``."""
        pol = self.library.policies[index]
        if self._linear is not None:
            law = self._linear.laws[index]
            return ActiveLaw(law, law.v, dict(law.equilibrium), pol.model, pol.action_names)
        if self.speed_mode == "nearest":
            return ActiveLaw(pol, pol.v, dict(pol.equilibrium), pol.model, pol.action_names)
        blended, eq = blend_for_speed(self.library, speed, self.problem)
        return ActiveLaw(blended, blended.v, eq, pol.model, pol.action_names)
