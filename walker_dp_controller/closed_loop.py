"""Offline closed loop: the 1 ms simulator driven by a policy library (no ROS).

This is what the ROS nodes do across processes, in one loop: at every TOP the
active policy (chosen by a velocity schedule) is looked up at the TOP pitch
rate and its actions are held until the next TOP.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from walker_sim.models.planar import PlanarParams
from walker_sim.simulator import Simulator

# The paper's Fig. 6: v switched every 5 s, starting from standing.
FIG6_SCHEDULE = (2.5, 1.0, 5.0, 0.75, 10.0, 2.5)
FIG6_HOLD = 5.0
SETTLE_TOL = 0.03  # rad/s


@dataclass
class ClosedLoopRun:
    """Per-TOP log of a closed-loop run (SI units)."""

    top_time: np.ndarray          # s
    top_pitch_rate: np.ndarray    # rad/s, actual
    desired_pitch_rate: np.ndarray  # rad/s, equilibrium of the active policy
    v: np.ndarray                 # m/s, design velocity of the active policy
    step_angle: np.ndarray        # rad, action taken at this TOP
    ankle_torque: np.ndarray      # N m
    hip_x: np.ndarray             # m, hip forward position at this TOP
    segments: list = field(default_factory=list)  # (t_start, t_end, v)
    fell: bool = False
    fall_reason: str = ""
    duration: float = 0.0


def run_schedule(library, schedule=FIG6_SCHEDULE, hold=FIG6_HOLD, params=PlanarParams(),
                 initial_pitch_rate: float = 0.0, controller=None) -> ClosedLoopRun:
    """Simulate ``len(schedule) * hold`` seconds, switching to policy ``schedule[k]`` at ``k * hold``.

    ``controller(policy, pitch_rate) -> (step_angle, ankle_torque)`` defaults
    to the policy's interpolated table lookup.
    """
    sim = Simulator(params, initial_pitch_rate)
    duration = len(schedule) * hold
    segments = [(k * hold, (k + 1) * hold, float(v)) for k, v in enumerate(schedule)]
    policies = [library.by_v(v) for v in schedule]
    ctrl = controller or (lambda pol, x: pol.action(x))
    rows = []
    end_ticks = int(round(duration / params.dt))

    def answer(t, x):
        k = min(int(t // hold), len(schedule) - 1)
        pol = policies[k]
        phi, tau = ctrl(pol, x)
        sim.set_action(phi, tau)
        hs = sim.hip_state()
        rows.append((t, x, pol.equilibrium["top_pitch_rate"], pol.v, phi, tau, hs.hip_x))

    answer(0.0, sim.omega)
    while sim.ticks < end_ticks and not sim.fallen:
        for ev in sim.advance():
            if ev.kind == "top" and ev.time < duration:
                answer(ev.time, ev.pitch_rate)
    cols = list(zip(*rows)) if rows else [[]] * 7
    arr = [np.asarray(c, dtype=float) for c in cols]
    return ClosedLoopRun(*arr, segments=segments, fell=sim.fallen, fall_reason=sim.fall_reason,
                         duration=duration)


def settle_table(run: ClosedLoopRun, tol: float = SETTLE_TOL) -> list:
    """Per segment: steps to settle and the achieved forward speed once settled.

    Steps to settle = the number of steps taken with the new policy (counted
    from the first TOP it answers) until the TOP pitch rate enters, and then
    stays within, ``tol`` of its equilibrium until the end of the segment
    (None if it never settles).
    The speed is hip distance over time between the settled TOP and the last
    TOP of the segment.
    """
    out = []
    for (t0, t1, v) in run.segments:
        sel = np.nonzero((run.top_time >= t0) & (run.top_time < t1))[0]
        # sel[0] is the TOP at which the new policy first acts; count the TOPs after it
        after = sel[1:]
        desired = run.desired_pitch_rate[sel[0]] if sel.size else np.nan
        within = np.abs(run.top_pitch_rate[after] - desired) <= tol
        steps = None
        for j in range(len(after)):
            if np.all(within[j:]):
                steps = j + 1
                break
        speed = np.nan
        if steps is not None and len(after) - steps >= 1:
            a, b = after[steps - 1], after[-1]
            speed = (run.hip_x[b] - run.hip_x[a]) / (run.top_time[b] - run.top_time[a])
        out.append({"t_start": t0, "v": v, "desired_top_pitch_rate": float(desired),
                    "steps_to_settle": steps, "steps_in_segment": int(len(after)),
                    "mean_forward_speed": float(speed),
                    "final_top_pitch_rate": float(run.top_pitch_rate[after[-1]]) if len(after) else np.nan})
    return out


def format_settle_table(rows) -> str:
    lines = ["| t (s) | v (m/s) | desired TOP rate (rad/s) | final TOP rate (rad/s) | steps to settle | forward speed (m/s) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        steps = "-" if r["steps_to_settle"] is None else str(r["steps_to_settle"])
        lines.append(f"| {r['t_start']:.0f} | {r['v']:g} | {r['desired_top_pitch_rate']:.3f} | "
                     f"{r['final_top_pitch_rate']:.3f} | {steps} | {r['mean_forward_speed']:.3f} |")
    return "\n".join(lines)
