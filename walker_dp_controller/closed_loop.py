"""Offline closed loop: a 1 ms simulator driven by a policy library (no ROS).

This is what the ROS nodes do across processes, in one loop: at every TOP the
active policy (chosen by a velocity schedule) is looked up at the TOP state
and its actions are held until the next TOP.  One runner serves every walker;
what differs (the simulator, what is observed at TOP, how the actions are
clipped and what else is logged) is the walker's :class:`Loop`, the
``CLOSED_LOOP`` of its problem module.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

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


@dataclass(frozen=True)
class Loop:
    """One walker's hooks of the closed loop.

    body: the simulated body (:func:`walker_sim.simulator.simulator_for`);
    observe(sim, pitch_rate) -> what is read at a TOP, the lookup state first;
    act(policy, observed, params) -> the actions, in ``set_action`` order;
    extras(policy, observed, actions) -> the walker's own per-TOP columns,
    named ``extra_names`` in ``run_cls``; trace(sim) -> one row of the
    ``trace_names`` columns, sampled every ``trace_every`` ticks at a tick
    boundary; json_tops(run) -> the walker's own ``tops`` keys of
    ``walker_dp simulate --json``.
    """

    body: str
    observe: Callable
    act: Callable
    run_cls: type = ClosedLoopRun
    extras: Callable | None = None
    extra_names: tuple = ()
    trace: Callable | None = None
    trace_names: tuple = ()
    json_tops: Callable | None = None


def run_tops(sim, answer, keep_going, on_tick=None):
    """The closed-loop core: ``answer(0.0, None)``, then advance and answer every TOP.

    ``answer(time, event)`` sets the next action; the loop runs while the
    walker stands and ``keep_going()``; ``on_tick()`` follows every advance.
    """
    answer(0.0, None)
    while keep_going() and not sim.fallen:
        for ev in sim.advance():
            if ev.kind == "top":
                answer(ev.time, ev)
        if on_tick is not None:
            on_tick()


def loop_of(model: str) -> Loop:
    """The closed-loop hooks of a registered walker (ValueError if it has none)."""
    from .problems import module_of
    loop = getattr(module_of(model), "CLOSED_LOOP", None)
    if loop is None:
        raise ValueError(f"the velocity-schedule closed loop is not available for --model {model}")
    return loop


def run_schedule(library, schedule=FIG6_SCHEDULE, hold=FIG6_HOLD, params=None,
                 initial_pitch_rate: float = 0.0, controller=None, loop: Loop | None = None,
                 trace_every: int = 10, **initial) -> ClosedLoopRun:
    """Simulate ``len(schedule) * hold`` seconds, switching to policy ``schedule[k]`` at ``k * hold``.

    ``loop`` defaults to the hooks of ``library.model`` (planar for a
    library without one).  ``controller(policy, *state) -> actions`` replaces
    the walker's clipped table lookup (the linear laws use it); ``initial``
    holds the walker's other initial TOP coordinates (``initial_torso_angle``).
    """
    from walker_sim.simulator import simulator_for
    loop = loop or loop_of(getattr(library, "model", "planar"))
    sim = simulator_for(loop.body, params, initial_pitch_rate=initial_pitch_rate, **initial)
    params = sim.params
    duration = len(schedule) * hold
    segments = [(k * hold, (k + 1) * hold, float(v)) for k, v in enumerate(schedule)]
    policies = [library.by_v(v) for v in schedule]
    act = loop.act if controller is None else (lambda pol, obs, p: controller(pol, *obs[:1]))
    rows, trace = [], []
    end_ticks = int(round(duration / params.dt))

    def answer(t, ev):
        if t >= duration:
            return
        pol = policies[min(int(t // hold), len(schedule) - 1)]
        obs = loop.observe(sim, sim.omega if ev is None else ev.pitch_rate)
        a = act(pol, obs, params)
        sim.set_action(*a)
        rows.append((t, obs[0], pol.equilibrium["top_pitch_rate"], pol.v, a[0], a[1], sim.hip_state().hip_x)
                    + (tuple(loop.extras(pol, obs, a)) if loop.extras else ()))

    def sample():
        if sim.at_boundary and sim.ticks % trace_every == 0:
            trace.append(loop.trace(sim))

    run_tops(sim, answer, lambda: sim.ticks < end_ticks, sample if loop.trace else None)
    n = 7 + len(loop.extra_names)
    cols = [np.asarray(c, dtype=float) for c in (zip(*rows) if rows else [[]] * n)]
    tr = [np.asarray(c, dtype=float) for c in zip(*trace)] if trace else [np.empty(0)] * len(loop.trace_names)
    return loop.run_cls(*cols[:7], segments=segments, fell=sim.fallen, fall_reason=sim.fall_reason,
                        duration=duration, **dict(zip(loop.extra_names, cols[7:])),
                        **dict(zip(loop.trace_names, tr)))


def run_json(run, rows, loop: Loop | None = None) -> dict:
    """The ``walker_dp simulate --json`` object: fell, segments and the per-TOP columns."""
    tops = {"time": run.top_time.tolist(), "pitch_rate": run.top_pitch_rate.tolist(),
            "desired_pitch_rate": run.desired_pitch_rate.tolist(),
            "step_angle": run.step_angle.tolist(), "ankle_torque": run.ankle_torque.tolist()}
    if loop is not None and loop.json_tops is not None:
        tops.update(loop.json_tops(run))
    return {"fell": run.fell, "fall_reason": run.fall_reason, "segments": rows, "tops": tops}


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
        steps = steps_to_settle(run.top_pitch_rate[after], desired, tol)
        speed = np.nan
        if steps is not None and len(after) - steps >= 1:
            a, b = after[steps - 1], after[-1]
            speed = (run.hip_x[b] - run.hip_x[a]) / (run.top_time[b] - run.top_time[a])
        out.append({"t_start": t0, "v": v, "desired_top_pitch_rate": float(desired),
                    "steps_to_settle": steps, "steps_in_segment": int(len(after)),
                    "mean_forward_speed": float(speed),
                    "final_top_pitch_rate": float(run.top_pitch_rate[after[-1]]) if len(after) else np.nan})
    return out


def steps_to_settle(xs, target, tol: float = SETTLE_TOL):
    """1 + the first index from which every ``xs`` stays within ``tol`` of ``target`` (None if none)."""
    within = np.abs(np.asarray(xs) - target) <= tol
    return next((j + 1 for j in range(len(within)) if np.all(within[j:])), None)


def format_settle_table(rows) -> str:
    lines = ["| t (s) | v (m/s) | desired TOP rate (rad/s) | final TOP rate (rad/s) | steps to settle | forward speed (m/s) |",
             "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        steps = "-" if r["steps_to_settle"] is None else str(r["steps_to_settle"])
        lines.append(f"| {r['t_start']:.0f} | {r['v']:g} | {r['desired_top_pitch_rate']:.3f} | "
                     f"{r['final_top_pitch_rate']:.3f} | {steps} | {r['mean_forward_speed']:.3f} |")
    return "\n".join(lines)
