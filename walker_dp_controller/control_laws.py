"""The control law the controller node applies for a speed command (pure, no ROS).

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
the library's range is tracked.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .problems.planar import planar_equilibrium
from .linear_laws import LinearLibrary

CONTROLLER_TYPES = ("dp", "gain_scheduled", "lqr")
SPEED_MODES = ("nearest", "blend")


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
        self._linear = None if controller_type == "dp" else LinearLibrary(library, controller_type)

    def law_for(self, index: int, speed: float) -> ActiveLaw:
        """The law for library policy ``index`` (the nearest) or, when blending, for ``speed``."""
        pol = self.library.policies[index]
        if self._linear is not None:
            law = self._linear.laws[index]
            return ActiveLaw(law, law.v, dict(law.equilibrium), pol.model)
        if self.speed_mode == "nearest":
            return ActiveLaw(pol, pol.v, dict(pol.equilibrium), pol.model)
        blended = self.library.blend(speed)
        eq = planar_equilibrium(blended)
        return ActiveLaw(blended, blended.v, eq, pol.model)
