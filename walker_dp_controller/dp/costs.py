"""One-step cost terms of the paper, equations (3)-(5), as named functions.

    c(x, u) = w_torque tau^2 + w_swing (phi / T^2)^2
              + w_velocity (2 l sin(phi / 2) / T - v)^2
              [+ w_swing (phi_roll / T^2)^2]      (eq. 4, walker with roll)
              [+ w_torso psi_d^2]                 (eq. 5, walker with torso)

with the paper's weights 10, 1 (the swing penalty "weighted by 0.1 relative to
the other penalties"), 10 and 100.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np


@dataclass(frozen=True)
class CostWeights:
    torque: float = 10.0
    swing: float = 1.0
    velocity: float = 10.0
    torso: float = 100.0

    def to_dict(self) -> dict:
        return asdict(self)


def torque_term(ankle_torque):
    """tau^2 (N^2 m^2)."""
    return np.square(ankle_torque)


def swing_term(step_angle, step_time):
    """(phi / T^2)^2: squared swing-leg acceleration estimate (rad^2/s^4)."""
    return np.square(np.asarray(step_angle) / np.square(step_time))


def step_speed(step_angle, step_time, leg_length=1.0):
    """2 l sin(phi/2) / T: mean forward speed over the step (m/s)."""
    return 2.0 * leg_length * np.sin(0.5 * np.asarray(step_angle)) / np.asarray(step_time)


def planar_cost(step_angle, ankle_torque, step_time, v, weights=CostWeights(), leg_length=1.0):
    """Equation (3)."""
    return (weights.torque * torque_term(ankle_torque)
            + weights.swing * swing_term(step_angle, step_time)
            + weights.velocity * np.square(step_speed(step_angle, step_time, leg_length) - v))
