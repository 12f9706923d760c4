"""Controller-side translation of ROS message fields (no rclpy here).

``cmd_vel`` speeds become a policy choice (:func:`choose_policy`), and the
active policy is described on ``active_policy`` as JSON
(:func:`active_policy_json`).  The ``top`` and ``step_command`` layouts are
shared with the simulator and live in :mod:`walker_sim.ros_msgs`.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class SpeedChoice:
    """What a commanded speed (m/s) selects from a policy library."""

    index: int                 # policy index in the library (ascending equilibrium speed)
    policy: object             # the PolicyTable
    commanded_speed: float     # m/s, as received
    used_speed: float          # m/s, after clamping to the library's range
    warning: str = ""          # why the command was clamped, if it was
    warning_kind: str = ""     # 'backwards', 'slower' or 'faster' (for per-kind throttling)


def choose_policy(library, speed: float) -> SpeedChoice:
    """The policy whose equilibrium forward speed is closest to ``speed``.

    Raises ValueError for a speed that is not finite (the caller keeps its
    current policy).  Speeds outside the library's range are clamped to it,
    with a warning text saying so.
    """
    speed = float(speed)
    if not math.isfinite(speed):
        raise ValueError(f"commanded speed {speed!r} m/s is not finite")
    lo, hi = library.speed_range
    used, warning, kind = speed, "", ""
    if speed < lo:
        used = lo
        kind = "backwards" if speed < 0 else "slower"
        what = "walking backwards is not possible" if speed < 0 else "slower than the slowest policy"
        warning = f"commanded speed {speed:g} m/s: {what}; using {lo:.3f} m/s"
    elif speed > hi:
        used, kind = hi, "faster"
        warning = f"commanded speed {speed:g} m/s is above the fastest policy; using {hi:.3f} m/s"
    index, policy = library.select(used)
    return SpeedChoice(index, policy, speed, used, warning, kind)


def active_policy_json(policy, index: int, commanded_speed: float) -> str:
    """The ``active_policy`` message text.

    Keys: ``v`` (m/s, the cost's desired velocity the policy was designed
    with), ``forward_speed`` (m/s, its equilibrium forward speed),
    ``top_pitch_rate`` (rad/s, its equilibrium TOP pitch rate: the desired
    TOP pitch rate), ``step_angle`` (rad) and ``ankle_torque`` (N m) at
    equilibrium (the torso models add ``torso_angle``, rad, the equilibrium
    torso target; the roll set adds ``step_roll``, rad), ``commanded_speed``
    (m/s, as received; null before any cmd_vel), ``index`` and ``model``.
    """
    eq = policy.equilibrium
    body = {k: float(eq[k]) for k in ("forward_speed", "top_pitch_rate", "step_angle", "ankle_torque")}
    body.update({k: float(eq[k]) for k in ("torso_angle", "step_roll") if k in eq})
    body.update(v=float(policy.v), index=int(index), model=policy.model,
                commanded_speed=None if commanded_speed is None else float(commanded_speed))
    return json.dumps(body, sort_keys=True)
