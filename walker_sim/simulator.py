"""Stateful 1 ms simulator core of the planar walker (no ROS in here).

The core integrates the model's stance dynamics with RK4 on a fixed 1 ms grid
and locates touchdown and TOP inside a tick by Newton iteration on the
integrated trajectory, so events are not quantised to the 1 ms grid.

Usage (what the simulator node does)::

    sim = Simulator()                      # standing at TOP, waiting for an action
    sim.set_action(step_angle, ankle_torque)
    while True:
        events = sim.advance()             # to the next 1 ms boundary or a TOP
        for ev in events: ...              # 'touchdown', 'top', 'fall'
        if sim.awaiting_action: ...        # a TOP was reached: answer it
        if sim.at_boundary: ...            # publish hip state at sim.time_ns

``advance`` stops exactly at a TOP so that the action answering that TOP can
be applied from the TOP instant (lockstep); in real time the caller simply
keeps advancing and the previous action stays in force until a new one is set.

Perturbations (see :mod:`walker_sim.perturbations` and
``docs/planar_model.md``, "Terrain and pushes"), all inert when unused:

* ``Simulator(params, rate, terrain=Terrain.random(0.02, seed=1))``: the
  swing foot lands on the next foothold's height; ``foot_z`` is the stance
  foot's height; a foothold out of the swing foot's reach is a fall
  (``tripped`` or ``missed_foothold``).  Planar walker only: the torso and
  roll models' touchdown guards assume flat ground;
* :meth:`Simulator.apply_push` (now) and :meth:`Simulator.schedule_push`
  (at a sim time or a phase of the step, applied at that exact instant
  inside a tick): a horizontal impulse on the hip, for all three walkers
  (lateral too for the walker with roll);
* model mismatch: construct with ``ModelMismatch.apply(params)`` and
  saturate commands with :func:`walker_sim.perturbations.saturate_action`;
  TOP noise is the caller's (it perturbs what the controller sees).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from . import perturbations as pert
from .models import planar
from .models.planar import PlanarParams

TICK_NS = 1_000_000  # 1 ms in nanoseconds
STAND_LIMIT = 0.6    # rad: |theta| beyond this while standing is a fall ('lost_balance')


@dataclass
class Event:
    """Something that happened inside a tick."""

    kind: str              # 'top', 'touchdown', 'stand' or 'fall'
    time: float            # s of sim time (exact, not on the 1 ms grid)
    step: int              # step index: number of TOPs since reset (first TOP is 0)
    pitch_rate: float      # rad/s at the event
    reason: str = ""       # for 'fall': one of planar.REASONS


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


class Simulator:
    """1 ms hybrid simulator of the planar walker."""

    terrain = None  # None: flat ground (the paper); else a walker_sim.perturbations.Terrain

    def __init__(self, params: PlanarParams = PlanarParams(), initial_pitch_rate: float = 0.0,
                 terrain=None):
        self.params = params
        if terrain is not None and not callable(getattr(terrain, "height", None)):
            raise ValueError("terrain must provide height(step_index) -> m (walker_sim.perturbations.Terrain)")
        self.terrain = terrain
        self.reset(initial_pitch_rate)

    # -- state ----------------------------------------------------------------
    def reset(self, pitch_rate: float = 0.0) -> None:
        """Back to TOP over a foot at x = 0 with the given pitch rate (0 = standing)."""
        if not (math.isfinite(pitch_rate) and 0.0 <= pitch_rate <= self.params.max_pitch_rate):
            raise ValueError(f"initial pitch rate must be in [0, {self.params.max_pitch_rate}] rad/s, "
                             f"got {pitch_rate!r}")
        self.theta = 0.0
        self.omega = float(pitch_rate)
        self.foot_x = 0.0
        self.ticks = 0               # completed 1 ms ticks
        self.offset = 0.0            # s already integrated inside the current tick
        self.step = 0
        self.phase = 1               # 1: TOP -> touchdown, 2: touchdown -> TOP
        self.step_angle = 0.3
        self.ankle_torque = 0.0
        self.fallen = False
        self.fall_reason = ""
        self.awaiting_action = True  # at TOP, step 0
        self.last_top_time = 0.0
        self.last_top_rate = float(pitch_rate)
        self.last_step_time = float("nan")
        self.mode = "walk"           # 'walk', 'stopping' (last step before standing) or 'stand'
        self.low_level = None        # callable (theta, omega) -> ankle torque, run every tick in 'stand'
        self._pending_law = None
        self.foot_z = 0.0            # m, stance foot height (terrain)
        self._td_key = self._td = None  # cached touchdown angle of the current step (terrain)
        self._pushes = []            # scheduled: dicts with impulse, lateral, at_time or (at_phase, step)
        # (time s, impulse N s, pitch-rate change rad/s, lateral N s, roll-rate change rad/s), in order
        self.pushes_applied = []

    @property
    def time(self) -> float:
        """Sim time in seconds."""
        return self.ticks * self.params.dt + self.offset

    @property
    def time_ns(self) -> int:
        return self.ticks * TICK_NS + int(round(self.offset * 1e9))

    @property
    def at_boundary(self) -> bool:
        return self.offset == 0.0

    def set_action(self, step_angle: float, ankle_torque: float) -> None:
        """Apply a step command from now until the next TOP. Raises ValueError if out of range."""
        p = self.params
        if not (math.isfinite(step_angle) and 0.0 < step_angle < p.max_step_angle):
            raise ValueError(f"step_angle must be in (0, {p.max_step_angle}) rad, got {step_angle!r}")
        if not (math.isfinite(ankle_torque) and abs(ankle_torque) <= p.max_ankle_torque + 1e-9):
            raise ValueError(f"ankle_torque must be in [-{p.max_ankle_torque}, {p.max_ankle_torque}] N m, "
                             f"got {ankle_torque!r}")
        # rounding of an interpolated saturated torque (1 + 2e-16) is clamped, not refused
        ankle_torque = max(-p.max_ankle_torque, min(p.max_ankle_torque, ankle_torque))
        self.step_angle = float(step_angle)
        self.ankle_torque = float(ankle_torque)
        self.awaiting_action = False

    def request_stop(self, step_angle: float, ankle_torque: float, law) -> None:
        """Take this last step, then hand the ankle to ``law`` every 1 ms from touchdown on.

        ``law(theta, omega) -> ankle torque`` (N m, saturated by the caller's
        law) is the low-level standing controller; no TOP events occur while
        standing.  Call at a TOP (like :meth:`set_action`).
        """
        if not callable(law):
            raise ValueError("the standing law must be callable (theta, omega) -> torque")
        self.set_action(step_angle, ankle_torque)
        self._pending_law = law
        self.mode = "stopping"

    def resume_walking(self, step_angle: float, ankle_torque: float) -> Event:
        """Leave 'stand': the current state is treated as a TOP and this step starts now.

        Returns the 'top' event of the new step (the pitch rate is the current one).
        """
        ev = self.release_stand()
        self.set_action(step_angle, ankle_torque)
        return ev

    def release_stand(self) -> Event:
        """Leave 'stand' at the current state, treated as a TOP that awaits its action.

        The standing law's last torque stays in force until :meth:`set_action`.
        """
        if self.mode != "stand":
            raise ValueError(f"resume_walking needs mode 'stand', the walker is in {self.mode!r}")
        self.mode = "walk"
        self.low_level = None
        self.phase = 1
        self.step += 1
        self.last_top_time = self.time
        self.last_top_rate = self.omega
        self.awaiting_action = True
        return Event("top", self.time, self.step, self.omega)

    def at_rest(self, tol: float = 0.02) -> bool:
        """Standing still: |pitch| < tol rad and |pitch rate| < tol rad/s."""
        return abs(self.theta) < tol and abs(self.omega) < tol

    def _stand_tick(self, events: list) -> list:
        """One 1 ms tick under the low-level law: torque from the state at the tick start."""
        p = self.params
        tau = float(self.low_level(self.theta, self.omega))
        self.ankle_torque = max(-p.max_ankle_torque, min(p.max_ankle_torque, tau))
        h = p.dt - self.offset
        while self._pushes:
            due = [(push["at_time"] - self.time, i) for i, push in enumerate(self._pushes)
                   if "at_time" in push and push["at_time"] - self.time <= h]
            if not due:
                break
            s, i = min(due)
            s = max(s, 0.0)
            self.theta, self.omega = self._rk4(self.theta, self.omega, s)
            self.offset += s
            h -= s
            self._fire(i)
        self.theta, self.omega = self._rk4(self.theta, self.omega, h)
        self.offset += h
        if abs(self.theta) > STAND_LIMIT:
            self._fall("lost_balance", events)
        self._finish_tick()
        return events

    def hip_state(self) -> HipState:
        p = self.params
        l = p.leg_length
        s, c = math.sin(self.theta), math.cos(self.theta)
        return HipState(self.theta, self.omega, planar.swing_hip_angle(self.theta),
                        2.0 * self.omega, self.foot_x + l * s, self.foot_z + l * c,
                        l * c * self.omega, -l * s * self.omega, self.foot_x, self.foot_z)

    # -- perturbations --------------------------------------------------------
    lateral_pushes = False   # the planar walkers have no lateral dynamics (RollSimulator: True)

    def _check_lateral(self, lateral: float) -> None:
        if not (isinstance(lateral, (int, float)) and math.isfinite(lateral)):
            raise ValueError(f"lateral push impulse must be a finite number (N s), got {lateral!r}")
        if lateral != 0.0 and not self.lateral_pushes:
            raise ValueError(f"{type(self).__name__} is planar: a lateral push has no effect on it "
                             f"(got lateral = {lateral} N s)")

    def apply_push(self, impulse: float, lateral: float = 0.0) -> float:
        """Apply a horizontal impulse (N s; ``impulse`` + forward, ``lateral`` + right) on the hip now.

        The stance foot is pinned and the leg is massless and rigid, so the
        ground takes the impulse's component along the leg and the angular
        momentum about the stance foot changes by ``l cos(theta) J``:
        ``delta omega = J cos(theta) / (m l)`` (1 rad/s per N s at TOP for the
        paper's walker).  Subclasses change the state through their model's
        ``push_velocity_change``.  Returns delta omega (rad/s); 0 once fallen.
        A push that reverses the walker is caught by the usual fall detection.
        ``pushes_applied`` gets ``(time, impulse, delta omega, lateral, delta
        roll rate)``.
        """
        pert.check_push(impulse, at_time=0.0)
        self._check_lateral(lateral)
        if self.fallen:
            return 0.0
        d, d_roll = self._push_state(float(impulse), float(lateral))
        self.pushes_applied.append((self.time, float(impulse), d, float(lateral), d_roll))
        return d

    def _push_state(self, impulse: float, lateral: float) -> tuple:
        """Change the state by the push; returns (delta omega, delta roll rate)."""
        p = self.params
        d = impulse * math.cos(self.theta) / (p.mass * p.leg_length)
        self.omega += d
        return d, 0.0

    def schedule_push(self, impulse: float, at_time: float | None = None, at_phase: float | None = None,
                      lateral: float = 0.0) -> None:
        """Schedule a push at sim time ``at_time`` (s, not in the past) or at a phase of the step.

        ``at_phase`` f in [0, 1): when the stance angle reaches ``f * theta_td``
        in phase 1 (TOP to touchdown; theta_td = phi/2 on flat ground), in the
        current step if it has not passed that angle yet, else in the next
        one.  f = 0 pushes at the TOP instant, after the action answering it.
        The push is applied at that exact instant inside a tick.
        """
        pert.check_push(impulse, at_time, at_phase)
        self._check_lateral(lateral)
        if at_time is not None:
            if at_time < self.time - 1e-12:
                raise ValueError(f"push at_time {at_time} s is in the past (sim time {self.time:.6f} s)")
            self._pushes.append({"impulse": float(impulse), "lateral": float(lateral),
                                 "at_time": float(at_time)})
            return
        step = self.step
        if self.phase == 2 or self.mode == "stand":
            step += 1
        elif self.theta > 0.0:
            td = self._touchdown_target()
            if td is None or self.theta >= at_phase * td:
                step += 1
        self._pushes.append({"impulse": float(impulse), "lateral": float(lateral),
                             "at_phase": float(at_phase), "step": step})

    @property
    def pending_pushes(self) -> int:
        return len(self._pushes)

    def _height_change(self) -> float:
        if self.terrain is None:
            return 0.0
        return float(self.terrain.height(self.step + 1)) - float(self.terrain.height(self.step))

    def _touchdown_target(self):
        """Stance angle of touchdown for the current step angle and foothold (None if unreachable)."""
        if self.terrain is None:
            return 0.5 * self.step_angle
        key = (self.step, self.step_angle)      # fixed for a step: computed once, not every tick
        if key != self._td_key:
            th, reason = pert.touchdown_angle_scalar(self.step_angle, self._height_change(),
                                                     self.params.leg_length)
            self._td_key, self._td = key, (None if reason else th)
        return self._td

    def _due_push(self, h: float, target):
        """(index, s) of the first scheduled push inside the next ``h`` s of walking, or (None, h)."""
        best, s_best = None, h
        for i, push in enumerate(self._pushes):
            if "at_time" in push:
                s = max(push["at_time"] - self.time, 0.0)
            elif self.phase == 1 and self.step >= push["step"] and target is not None:
                tp = push["at_phase"] * target
                if self.theta >= tp:
                    s = 0.0
                elif self.omega >= 0.0 and self._theta_after(h) >= tp:
                    s = self._time_to_theta(h, tp)
                else:
                    continue
            else:
                continue
            if s <= s_best and (best is None or s < s_best):
                best, s_best = i, s
        return best, s_best

    def _balanced_at_top(self) -> bool:
        """At TOP, at rest, with no torque: nothing moves until pushed (the subclasses add
        their own state)."""
        return self.phase == 1 and self.theta == 0.0 and self.omega == 0.0 and self.ankle_torque == 0.0

    def _wait_for_push(self, h: float, fire) -> bool:
        """Balanced at TOP with a push pending: let ``h`` pass, and fire push ``fire`` at its end.

        True when a push fired (the caller goes on with its tick); False when
        the tick is finished.
        """
        self.offset += h
        if fire is not None:
            self._fire(fire)
            return True
        self._finish_tick()
        return False

    def _cut_at_push(self, h: float, target):
        """The next ``h`` of integration, cut at a scheduled push inside it.

        Fires a push due now and returns None (the caller restarts its step);
        else ``(h, index)``, with ``h`` shortened to the push's instant and the
        push's index, or ``(h, None)`` with no push inside ``h``.
        """
        if not self._pushes:
            return h, None
        fire, h_push = self._due_push(h, target)
        if fire is None:
            return h, None
        if h_push <= 0.0:
            self._fire(fire)
            return None
        return h_push, fire

    def _fire(self, index: int) -> None:
        push = self._pushes.pop(index)
        self.apply_push(push["impulse"], push["lateral"])

    def _theta_after(self, h: float) -> float:
        """Stance angle after ``h`` s of the current phase (the subclasses' state has more)."""
        return self._rk4(self.theta, self.omega, h)[0]

    def _time_to_theta(self, h: float, target: float) -> float:
        """Time s in (0, h] at which the stance angle reaches ``target``."""
        return self._crossing(self.theta, self.omega, h, target)[0]

    # -- integration ----------------------------------------------------------
    def _rk4(self, theta: float, omega: float, h: float):
        p = self.params
        k = p.mass * p.gravity * p.leg_length / p.inertia
        b = self.ankle_torque / p.inertia

        def acc(th):
            return k * math.sin(th) + b

        a1 = acc(theta)
        a2 = acc(theta + 0.5 * h * omega)
        a3 = acc(theta + 0.5 * h * (omega + 0.5 * h * a1))
        a4 = acc(theta + h * (omega + 0.5 * h * a2))
        theta_n = theta + h * omega + h * h / 6.0 * (a1 + a2 + a3)
        omega_n = omega + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return theta_n, omega_n

    def _crossing(self, theta0, omega0, h, target):
        """Time s in (0, h] at which theta reaches ``target``, and the state there."""
        th1, om1 = self._rk4(theta0, omega0, h)
        # cubic Hermite guess, then Newton on the RK4 trajectory
        s = h * (target - theta0) / (th1 - theta0) if th1 != theta0 else h
        s = min(max(s, 0.0), h)
        for _ in range(4):
            th, om = self._rk4(theta0, omega0, s)
            if om == 0.0:
                break
            s_new = min(max(s - (th - target) / om, 0.0), h)
            if abs(s_new - s) < 1e-13:
                s = s_new
                break
            s = s_new
        th, om = self._rk4(theta0, omega0, s)
        return s, target, om

    def _fall(self, reason: str, events: list) -> None:
        self.fallen = True
        self.fall_reason = reason
        events.append(Event("fall", self.time, self.step, self.omega, reason))

    def advance(self) -> list:
        """Integrate to the next 1 ms boundary, or stop early exactly at a TOP.

        Returns the events of this call.  Does nothing once fallen.  At a TOP
        the step counter advances and ``awaiting_action`` becomes True; the
        previous action stays in force until :meth:`set_action` is called.
        """
        events: list = []
        if self.fallen:
            # frozen where it fell; sim time keeps running
            self._finish_tick()
            return events
        p = self.params
        if self.mode == "stand":
            return self._stand_tick(events)
        if self._balanced_at_top() and not self._pushes:
            # balanced at TOP with no torque: time passes, nothing moves
            self._finish_tick()
            return events
        while True:
            h = p.dt - self.offset
            if h <= 1e-15:
                self._finish_tick()
                return events
            target = self._touchdown_target() if self.phase == 1 else None
            if self.phase == 1 and target is None:
                if self._balanced_at_top():
                    target = math.inf  # balanced at TOP: nothing moves until pushed
                else:
                    # the next foothold is out of the swing foot's reach
                    dh = self._height_change()
                    self._fall(pert.REASONS[pert.TRIPPED if dh > 0 else pert.MISSED_FOOTHOLD], events)
                    self._finish_tick()
                    return events
            cut = self._cut_at_push(h, target)
            if cut is None:
                continue                      # a push fired at this instant
            h, fire = cut
            th1, om1 = self._rk4(self.theta, self.omega, h)
            if self.phase == 1:
                if th1 >= target and self.omega >= 0.0:
                    s, th, om = self._crossing(self.theta, self.omega, h, target)
                    self.offset += s
                    self.theta, self.omega = planar.impact(th, om, self.step_angle)
                    if self.terrain is None:
                        self.foot_x += 2.0 * p.leg_length * math.sin(0.5 * self.step_angle)
                    else:
                        self.foot_x += p.leg_length * (math.sin(th) + math.sin(self.step_angle - th))
                        self.foot_z += self._height_change()
                    self.phase = 2
                    events.append(Event("touchdown", self.time, self.step, self.omega))
                    if self.mode == "stopping":
                        self.mode = "stand"
                        self.low_level, self._pending_law = self._pending_law, None
                        events.append(Event("stand", self.time, self.step, self.omega))
                        if self.offset < p.dt - 1e-15:
                            return self._stand_tick(events)
                        self._finish_tick()
                        return events
                    continue
                if om1 < 0.0:
                    self.theta, self.omega = th1, om1
                    self.offset += h
                    self._fall(planar.REASONS[planar.FELL_BACK], events)
                    self._finish_tick()
                    return events
            else:
                if th1 >= 0.0:
                    s, th, om = self._crossing(self.theta, self.omega, h, 0.0)
                    self.offset += s
                    self.theta, self.omega = 0.0, om
                    if om > p.max_pitch_rate:
                        self._fall(planar.REASONS[planar.TOO_FAST], events)
                        self._finish_tick()
                        return events
                    return self._top_reached(om, events)
                if om1 <= 0.0:
                    self.theta, self.omega = th1, om1
                    self.offset += h
                    self._fall(planar.REASONS[planar.NO_TOP], events)
                    self._finish_tick()
                    return events
            self.theta, self.omega = th1, om1
            if fire is not None:
                self.offset += h
                self._fire(fire)
                continue
            self._finish_tick()
            return events

    def _top_reached(self, pitch_rate: float, events: list) -> list:
        """Bookkeeping of a TOP reached inside the tick (the state is already at it)."""
        self.step += 1
        self.phase = 1
        self.last_step_time = self.time - self.last_top_time
        self.last_top_time = self.time
        self.last_top_rate = pitch_rate
        self.awaiting_action = True
        events.append(Event("top", self.time, self.step, pitch_rate))
        if self.offset >= self.params.dt - 1e-15:
            self._finish_tick()
        return events

    def _finish_tick(self) -> None:
        self.ticks += 1
        self.offset = 0.0

    def run_to_top(self, max_time: float = 10.0) -> Event | None:
        """Advance until the next TOP or fall (convenience for offline use)."""
        t_end = self.time + max_time
        while self.time < t_end:
            for ev in self.advance():
                if ev.kind in ("top", "fall"):
                    return ev
            if self.fallen:
                return None
        return None
