"""The controller's walk / stop / stand mode machine (no rclpy here).

``cmd_vel`` speeds and TOPs drive it; the node turns its answers into
messages.  Modes:

* ``walk``: every TOP is answered by the active policy;
* ``stopping`` (after a cmd_vel of 0, REP 103's zero twist): the next TOP is
  answered by the stopping step into the standing basin, or, when no single
  step reaches it, by the slowest policy until one does;
* ``standing``: the stopping step went out; the simulator stands on the 1 ms
  standing law until a non-zero cmd_vel sends the start command.

Only walkers with a standing law (``can_stand``: the planar walker and the
walker with a torso, both torso variants) stop; for the others a cmd_vel of
0 is a request for the slowest policy, with the warning
:attr:`ModeMachine.CANNOT_STAND`.  The roll walker cannot stand on its point
foot: with no roll torque its roll about upright is an unactuated inverted
pendulum (``docs/roll_model.md``, "Standing"); it keeps walking at its slowest
policy, whose roll stays bounded because every step re-places the foot.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

WALK, STOPPING, STANDING = "walk", "stopping", "standing"


@dataclass(frozen=True)
class SpeedDecision:
    """What the node does for one cmd_vel speed."""

    stop: bool = False           # log "stopping at the next TOP" (the mode became stopping)
    start: bool = False          # send the start command (leave standing)
    switch: bool = False         # choose the policy for this speed
    cannot_stand: bool = False   # warn: a speed of 0 for a walker that cannot stand


class ModeMachine:
    """The mode (``walk``, ``stopping``, ``standing``) and its transitions."""

    #: what the node logs for a cmd_vel of 0 when the walker cannot stand
    CANNOT_STAND = ("no standing law for this walker (the roll walker cannot stand on its point foot "
                    "without a roll torque: docs/roll_model.md, \"Standing\"); cmd_vel 0 walks at the "
                    "slowest policy")

    def __init__(self, can_stand: bool):
        self.can_stand = can_stand
        self.mode = WALK

    def on_speed(self, speed: float) -> SpeedDecision:
        """A commanded forward speed (m/s, as received; may be NaN)."""
        if speed == 0.0 and self.can_stand:
            if self.mode == WALK:
                self.mode = STOPPING
                return SpeedDecision(stop=True)
            return SpeedDecision()          # already stopping or standing
        start = self.mode == STANDING and math.isfinite(speed)
        if math.isfinite(speed):
            self.mode = WALK
        return SpeedDecision(start=start, switch=True, cannot_stand=speed == 0.0)

    @property
    def wants_stopping_step(self) -> bool:
        """This TOP should be answered by the stopping step, if one reaches the standing basin."""
        return self.mode == STOPPING

    def on_top(self, stopping_step_found: bool) -> str:
        """Which answer a TOP gets: ``stand`` (the stopping step; the mode becomes standing),
        ``slowest`` (stopping, but no step reaches the basin yet) or ``policy``."""
        if self.mode != STOPPING:
            return "policy"
        if stopping_step_found:
            self.mode = STANDING
            return "stand"
        return "slowest"
