"""The stateful 1 ms hybrid simulator core of every walker (no ROS in here).

One integrator, one crossing search and one advance loop for all walkers:
the core integrates the model's stance dynamics with RK4 (:func:`rk4`) on a
fixed 1 ms grid and locates touchdown and TOP inside a tick by Newton
iteration on the integrated trajectory (:func:`crossing`), so events are not
quantised to the 1 ms grid.  What differs between walkers (the second
coordinate, the dynamics, the touchdown guard, the impact, the walker's own
falls, pushes, the hip state, the third action) is a hook of the walker's
model module (:class:`walker_sim.models.hooks.SimulatorHooks`):
:class:`Simulator` is the core bound to the planar walker's hooks,
:class:`TorsoSimulator` and :class:`RollSimulator` bind the torso's and the
roll walker's, and :func:`simulator_for` builds the simulator of any body of
the registry (:mod:`walker_sim.walkers`).

Usage (what the simulator node does)::

    sim = Simulator()                      # standing at TOP, waiting for an action
    sim.set_action(step_angle, ankle_torque)        # TorsoSimulator: + torso_target,
    while True:                                     # RollSimulator: + step_roll
        events = sim.advance()             # to the next 1 ms boundary or a TOP
        for ev in events: ...              # 'touchdown', 'top', 'stand', 'fall'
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
  (``tripped`` or ``missed_foothold``).  The planar, torso and roll walkers
  (hooks with ``terrain = True``; ``docs/torso_model.md`` and
  ``docs/roll_model.md``, "Terrain"); the TOP stays theta = 0 over the
  stance foot, whatever its height;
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
from dataclasses import dataclass

from . import walkers
from .models import planar, roll, torso
from .models.hooks import HipState, SimulatorHooks, Touchdown, _minus_omega, within

TICK_NS = 1_000_000  # 1 ms in nanoseconds
STAND_LIMIT = 0.6    # rad: |theta| beyond this while standing is a fall ('lost_balance')

_FELL_BACK, _NO_TOP, _TOO_FAST = (planar.REASONS[c] for c in (planar.FELL_BACK, planar.NO_TOP, planar.TOO_FAST))


@dataclass
class Event:
    """Something that happened inside a tick."""

    kind: str              # 'top', 'touchdown', 'stand' or 'fall'
    time: float            # s of sim time (exact, not on the 1 ms grid)
    step: int              # step index: number of TOPs since reset (first TOP is 0)
    pitch_rate: float      # rad/s at the event
    reason: str = ""       # for 'fall': one of the walker's reasons (planar.REASONS, ...)


def check_push(impulse, at_time=None, at_phase=None) -> None:
    """Raise ValueError unless the push is finite and has exactly one of at_time/at_phase."""
    if not (isinstance(impulse, (int, float)) and math.isfinite(impulse)):
        raise ValueError(f"push impulse must be a finite number (N s), got {impulse!r}")
    if (at_time is None) == (at_phase is None):
        raise ValueError("give exactly one of at_time (s) or at_phase ([0, 1)) for a scheduled push")
    if at_time is not None and not (math.isfinite(at_time) and at_time >= 0.0):
        raise ValueError(f"push at_time must be finite and >= 0 s, got {at_time!r}")
    if at_phase is not None and not (math.isfinite(at_phase) and 0.0 <= at_phase < 1.0):
        raise ValueError(f"push at_phase must be in [0, 1), got {at_phase!r}")


class NotATerrain(TypeError, ValueError):
    """``terrain=`` is not a Terrain: a TypeError, and a ValueError as before the torso and roll walkers took terrain."""


# --- the integrator and the crossing search -------------------------------------

def rk4(acc, y, h):
    """One classic RK4 step of length ``h`` (s) of ``q'' = acc(y)`` for ``y = (theta, x, omega, x_rate)``.

    ``acc(y) -> (theta'', x'')`` (rad/s^2) is the walker's stance dynamics
    (its hooks' ``accel``).
    """
    th, ps, om, nu = y
    a1, b1 = acc(y)
    hh = 0.5 * h
    om2, nu2 = om + hh * a1, nu + hh * b1
    a2, b2 = acc((th + hh * om, ps + hh * nu, om2, nu2))
    om3, nu3 = om + hh * a2, nu + hh * b2
    a3, b3 = acc((th + hh * om2, ps + hh * nu2, om3, nu3))
    om4, nu4 = om + h * a3, nu + h * b3
    a4, b4 = acc((th + h * om3, ps + h * nu3, om4, nu4))
    h6 = h / 6.0
    return (th + h6 * (om + 2.0 * (om2 + om3) + om4), ps + h6 * (nu + 2.0 * (nu2 + nu3) + nu4),
            om + h6 * (a1 + 2.0 * (a2 + a3) + a4), nu + h6 * (b1 + 2.0 * (b2 + b3) + b4))


def crossing(acc, y0, y1, h, guard, rate):
    """Time s in [0, h] at which ``guard`` of the RK4 state from ``y0`` is 0, and the state there.

    ``y1`` is the RK4 state after ``h``, ``rate(y)`` the guard's time
    derivative.  The linear guess from the guard at both ends, then Newton on
    the RK4 trajectory (the crossing is the integrator's, to 1e-13 s).
    """
    f0, f1 = guard(y0), guard(y1)
    s = h * f0 / (f0 - f1) if f0 != f1 else h
    s = min(max(s, 0.0), h)
    for _ in range(8):
        y = rk4(acc, y0, s)
        d = rate(y)
        if d == 0.0:
            break
        s_new = min(max(s - guard(y) / d, 0.0), h)
        if abs(s_new - s) < 1e-13:
            s = s_new
            break
        s = s_new
    return s, rk4(acc, y0, s)


def _behind(y):     # the TOP guard: -theta reaches 0 (theta = 0) from phase 2
    return -y[0]


def _coordinate(i: int, name: str):
    def set_(self, value):
        y = list(self.y)
        y[i] = float(value)
        self.y = tuple(y)
    return property(lambda self: self.y[i], set_, doc=f"{name}: entry {i} of the state y")


# --- the core --------------------------------------------------------------------

class Simulator:
    """1 ms hybrid simulator of a walker; this class is the planar walker's (paper Section III).

    Subclasses bind another walker's hooks (``hooks_class``) and nothing
    else.  Construct with ``(params, initial_pitch_rate, *initial)``, the
    walker's extra TOP-0 state positionally or as ``initial_<name>`` keywords
    (the torso: ``initial_torso_angle, initial_torso_rate``; roll:
    ``initial_roll, initial_roll_rate``); ``terrain=`` for walkers that take it.
    """

    hooks_class: type = planar.PlanarHooks
    terrain = None  # None: flat ground (the paper); else a walker_sim.perturbations.Terrain

    theta = _coordinate(0, "rad, stance pitch from vertical, + forward")
    omega = _coordinate(2, "rad/s, stance pitch rate")

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for i, name in zip((1, 3), cls.hooks_class.extra):
            setattr(cls, name, _coordinate(i, name))

    def __init__(self, params=None, initial_pitch_rate: float = 0.0, *initial, terrain=None, **named):
        H = self.hooks_class
        self.params = H.params_type() if params is None else params
        if terrain is not None:
            if not H.terrain:
                raise TypeError(f"{type(self).__name__} takes no terrain: the touchdown guard of "
                                f"{H.title} assumes flat ground")
            if not callable(getattr(terrain, "height", None)):
                raise NotATerrain(f"terrain must be a walker_sim.perturbations.Terrain (height(step_index) -> m), "
                                  f"got {type(terrain).__name__}")
        self.terrain = terrain
        self.hooks: SimulatorHooks = H(self.params)
        extra = {}
        for key, value in named.items():
            if not key.startswith("initial_"):
                raise TypeError(f"{type(self).__name__}() got an unexpected keyword argument {key!r}")
            extra[key[len("initial_"):]] = value
        self.reset(initial_pitch_rate, *initial, **extra)

    # -- state ----------------------------------------------------------------
    def reset(self, pitch_rate: float = 0.0, *extra, **named) -> None:
        """Back to TOP over a foot at the origin with the given pitch rate (0 = standing).

        The walker's extra state (the torso's ``torso_angle, torso_rate``, the
        roll walker's ``roll, roll_rate``) positionally or by name.
        """
        H = self.hooks
        x, x_rate, action = H.initial(*extra, **named)
        if not (math.isfinite(pitch_rate) and 0.0 <= pitch_rate <= self.params.max_pitch_rate):
            raise ValueError(f"initial pitch rate must be in [0, {self.params.max_pitch_rate}] rad/s, "
                             f"got {pitch_rate!r}")
        self.y = (0.0, x, float(pitch_rate), x_rate)   # (theta, x, omega, x_rate)
        self.foot_x = self.foot_y = 0.0  # m, stance foot (x forward, y right)
        self.foot_z = 0.0            # m, stance foot height (terrain)
        self.stance_side = "right"   # name only: which foot is down (alternates at touchdown)
        self.ticks = 0               # completed 1 ms ticks
        self.offset = 0.0            # s already integrated inside the current tick
        self.step = 0
        self.phase = 1               # 1: TOP -> touchdown, 2: touchdown -> TOP
        self.step_angle = 0.3
        self.ankle_torque = 0.0
        self._action = action        # the walker's third action (None: none)
        if H.action_name:
            setattr(self, H.action_name, action)
        self.fallen = False
        self.fall_reason = ""
        self.awaiting_action = True  # at TOP, step 0
        self.last_top_time = 0.0
        self.last_top_rate = float(pitch_rate)
        self.last_step_time = float("nan")
        if H.top_name:
            setattr(self, H.top_name, (x, x_rate))
        self.mode = "walk"           # 'walk', 'stopping' (last step before standing) or 'stand'
        self.low_level = None        # the standing law, run every tick in 'stand' (hooks.stand_actions)
        self._pending_law = None
        self._pushes = []            # scheduled: dicts with impulse, lateral, at_time or (at_phase, step)
        # (time s, impulse N s, pitch-rate change rad/s, lateral N s, roll-rate change rad/s), in order
        self.pushes_applied = []
        self._td = None              # the current step's Touchdown (computed on first use)
        self._drive()

    def _drive(self) -> None:
        """The stance dynamics under the action in force."""
        self._acc = self.hooks.accel(self.ankle_torque, self.step_angle, self._action)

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

    @property
    def lateral_pushes(self) -> bool:
        """A lateral push has an effect (the walker with roll)."""
        return self.hooks.lateral_pushes

    @property
    def hip_torque(self) -> float:
        """N m, the hip torque in force (the torso's servo; 0 for the walkers without one)."""
        return self.hooks.hip_torque(self)

    def set_action(self, step_angle: float, ankle_torque: float, *extra, **named) -> None:
        """Apply a step command from now until the next TOP. Raises ValueError if out of range.

        The walker's third action (``torso_target``, ``step_roll``) follows,
        positionally or by name.
        """
        action = self.hooks.action(*extra, **named)
        p = self.params
        if not (math.isfinite(step_angle) and 0.0 < step_angle < p.max_step_angle):
            raise ValueError(f"step_angle must be in (0, {p.max_step_angle}) rad, got {step_angle!r}")
        tmax = p.max_ankle_torque
        # rounding of an interpolated saturated torque (1 + 2e-16) is clamped, not refused
        self.ankle_torque = max(-tmax, min(tmax, within("ankle_torque", ankle_torque, tmax, "N m", 1e-9)))
        self.step_angle = float(step_angle)
        if self.hooks.action_name:
            setattr(self, self.hooks.action_name, action)
        self._action = action
        self.awaiting_action = False
        self._td = None
        self._drive()

    def request_stop(self, step_angle: float, ankle_torque: float, law, *extra, **named) -> None:
        """Take this last step, then hand the ankle to ``law`` every 1 ms from touchdown on.

        ``law`` is the low-level standing controller, called every tick on the
        walker's time-resolved state (the hooks' ``stand_actions``: the planar
        walker's ``law(theta, omega) -> ankle torque``, the torso's
        ``law(theta, omega, psi, nu) -> (ankle torque, torso target)``); no TOP
        events occur while standing.  Call at a TOP (like :meth:`set_action`;
        the walker's third action of this last step follows ``law``).
        """
        if not self.hooks.can_stand:
            raise ValueError(f"stopping and standing are not available for {self.hooks.title}")
        if not callable(law):
            raise ValueError("the standing law must be callable on the time-resolved state")
        self.set_action(step_angle, ankle_torque, *extra, **named)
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
        if self.hooks.top_name:       # the TOP state is the standing one (the torso's psi, nu now)
            setattr(self, self.hooks.top_name, (self.y[1], self.y[3]))
        self.awaiting_action = True
        self._td = None
        return Event("top", self.time, self.step, self.omega)

    def at_rest(self, tol: float = 0.02) -> bool:
        """Standing still: |pitch| < tol rad and |pitch rate| < tol rad/s."""
        return abs(self.theta) < tol and abs(self.omega) < tol

    def hip_state(self) -> HipState:
        """The hip's state now (the walker's HipState: TorsoHipState, RollHipState)."""
        return self.hooks.hip_state(self)

    def _stand_tick(self, events: list) -> list:
        """One 1 ms tick under the low-level law: torque from the state at the tick start."""
        p = self.params
        tau, action = self.hooks.stand_actions(self.low_level, self.y)
        self.ankle_torque = max(-p.max_ankle_torque, min(p.max_ankle_torque, float(tau)))
        if action is not None:
            self._action = action
            setattr(self, self.hooks.action_name, action)
        self._drive()
        h = p.dt - self.offset
        while self._pushes:
            due = [(push["at_time"] - self.time, i) for i, push in enumerate(self._pushes)
                   if "at_time" in push and push["at_time"] - self.time <= h]
            if not due:
                break
            s, i = min(due)
            s = max(s, 0.0)
            self.y = rk4(self._acc, self.y, s)
            self.offset += s
            h -= s
            self._fire(i)
        self.y = rk4(self._acc, self.y, h)
        self.offset += h
        if abs(self.theta) > STAND_LIMIT:
            self._fall(planar.LOST_BALANCE, events)
        self._finish_tick()
        return events

    # -- perturbations --------------------------------------------------------
    def _check_lateral(self, lateral: float) -> None:
        if not (isinstance(lateral, (int, float)) and math.isfinite(lateral)):
            raise ValueError(f"lateral push impulse must be a finite number (N s), got {lateral!r}")
        if lateral != 0.0 and not self.lateral_pushes:
            raise ValueError(f"{type(self).__name__} is planar: a lateral push has no effect on it "
                             f"(got lateral = {lateral} N s)")

    def apply_push(self, impulse: float, lateral: float = 0.0) -> float:
        """Apply a horizontal impulse (N s; ``impulse`` + forward, ``lateral`` + right) on the hip now.

        The stance foot is pinned and the leg is massless and rigid, so the
        ground takes the impulse's component along the leg; the walker's
        model gives the velocity change (the planar walker's
        ``delta omega = J cos(theta) / (m l)``, 1 rad/s per N s at TOP for the
        paper's walker; the torso and roll models' ``push_velocity_change``).
        Returns delta omega (rad/s); 0 once fallen.  A push that reverses the
        walker is caught by the usual fall detection.  ``pushes_applied`` gets
        ``(time, impulse, delta omega, lateral, delta roll rate)``.
        """
        check_push(impulse, at_time=0.0)
        self._check_lateral(lateral)
        if self.fallen:
            return 0.0
        self.y, d, d_roll = self.hooks.push(self.y, float(impulse), float(lateral))
        self.pushes_applied.append((self.time, float(impulse), d, float(lateral), d_roll))
        return d

    def schedule_push(self, impulse: float, at_time: float | None = None, at_phase: float | None = None,
                      lateral: float = 0.0) -> None:
        """Schedule a push at sim time ``at_time`` (s, not in the past) or at a phase of the step.

        ``at_phase`` f in [0, 1): when the stance angle reaches ``f * theta_td``
        in phase 1 (TOP to touchdown; theta_td = phi/2 on flat ground), in the
        current step if it has not passed that angle yet, else in the next
        one.  f = 0 pushes at the TOP instant, after the action answering it.
        The push is applied at that exact instant inside a tick.
        """
        check_push(impulse, at_time, at_phase)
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
            level = self._touchdown().level
            if level is None or self.theta >= at_phase * level:
                step += 1
        self._pushes.append({"impulse": float(impulse), "lateral": float(lateral),
                             "at_phase": float(at_phase), "step": step})

    @property
    def pending_pushes(self) -> int:
        return len(self._pushes)

    def _touchdown(self) -> Touchdown:
        """The current step's touchdown, computed once per step and action."""
        if self._td is None:
            self._td = self.hooks.touchdown(self)
        return self._td

    def _due_push(self, h: float, level):
        """(index, s) of the first scheduled push inside the next ``h`` s of walking, or (None, h)."""
        best, s_best = None, h
        y = self.y
        for i, push in enumerate(self._pushes):
            if "at_time" in push:
                s = max(push["at_time"] - self.time, 0.0)
            elif self.phase == 1 and self.step >= push["step"] and level is not None:
                tp = push["at_phase"] * level
                if y[0] >= tp:
                    s = 0.0
                elif y[2] >= 0.0:
                    y1 = rk4(self._acc, y, h)
                    if y1[0] < tp:
                        continue
                    s = crossing(self._acc, y, y1, h, lambda z: tp - z[0], _minus_omega)[0]
                else:
                    continue
            else:
                continue
            if s <= s_best and (best is None or s < s_best):
                best, s_best = i, s
        return best, s_best

    def _balanced_at_top(self) -> bool:
        """At TOP, at rest, with nothing accelerating it: nothing moves until pushed."""
        y = self.y
        return (self.phase == 1 and y[0] == 0.0 and y[2] == 0.0 and y[3] == 0.0
                and self._acc(y) == (0.0, 0.0))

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

    def _cut_at_push(self, h: float, level):
        """The next ``h`` of integration, cut at a scheduled push inside it.

        Fires a push due now and returns None (the caller restarts its step);
        else ``(h, index)``, with ``h`` shortened to the push's instant and the
        push's index, or ``(h, None)`` with no push inside ``h``.
        """
        if not self._pushes:
            return h, None
        fire, h_push = self._due_push(h, level)
        if fire is None:
            return h, None
        if h_push <= 0.0:
            self._fire(fire)
            return None
        return h_push, fire

    def _fire(self, index: int) -> None:
        push = self._pushes.pop(index)
        self.apply_push(push["impulse"], push["lateral"])

    # -- the hybrid loop --------------------------------------------------------
    def _fall(self, reason: str, events: list) -> None:
        self.fallen = True
        self.fall_reason = reason
        events.append(Event("fall", self.time, self.step, self.omega, reason))

    def _fail(self, y, h: float, reason: str, events: list) -> list:
        """Fall at state ``y``, ``h`` s into the tick, and finish the tick."""
        self.y = y
        self.offset += h
        self._fall(reason, events)
        self._finish_tick()
        return events

    def advance(self) -> list:
        """Integrate to the next 1 ms boundary, or stop early exactly at a TOP.

        Returns the events of this call.  Does nothing once fallen.  At a TOP
        the step counter advances and ``awaiting_action`` becomes True; the
        previous action stays in force until :meth:`set_action` is called.
        Falls: ``fell_back``, ``no_top``, ``too_fast`` and the walker's own
        (``tripped``/``missed_foothold`` on terrain, ``lost_balance`` standing,
        ``torso_fell``, ``fell_sideways``, ``no_touchdown``, ``landed_past_top``).
        """
        events: list = []
        if self.fallen:
            # frozen where it fell; sim time keeps running
            self._finish_tick()
            return events
        if self.mode == "stand":
            return self._stand_tick(events)
        if not self._pushes and self._balanced_at_top():
            self._finish_tick()       # time passes, nothing moves
            return events
        p, H, acc = self.params, self.hooks, self._acc
        while True:
            h = p.dt - self.offset
            if h <= 1e-15:
                self._finish_tick()
                return events
            td = self._touchdown() if self.phase == 1 else None
            cut = self._cut_at_push(h, td.level if td is not None else None)
            if cut is None:
                continue                      # a push fired at this instant
            h, fire = cut
            if self._balanced_at_top():
                if self._wait_for_push(h, fire):
                    continue
                return events
            y = self.y
            if td is not None and td.fall:    # this step cannot land: it falls at its TOP
                return self._fail(y, 0.0, td.fall, events)
            y1 = rk4(acc, y, h)
            if self.phase == 1:
                if td.guard(y1) <= 0.0 and y[2] >= 0.0:
                    s, yc = crossing(acc, y, y1, h, td.guard, td.rate)
                    if td.exact:
                        yc = (td.level, yc[1], yc[2], yc[3])
                    reason = H.fell_at_event(yc)
                    if reason:
                        return self._fail(yc, s, reason, events)
                    self.offset += s
                    self.y, (self.foot_x, self.foot_y, self.foot_z) = H.impact(self, yc, td)
                    self.phase = 2
                    self.stance_side = "left" if self.stance_side == "right" else "right"
                    events.append(Event("touchdown", self.time, self.step, self.omega))
                    reason = H.fell_after_impact(self.y)
                    if reason:
                        return self._fail(self.y, 0.0, reason, events)
                    if self.mode == "stopping":
                        self.mode = "stand"
                        self.low_level, self._pending_law = self._pending_law, None
                        events.append(Event("stand", self.time, self.step, self.omega))
                        if self.offset < p.dt - 1e-15:
                            return self._stand_tick(events)
                        self._finish_tick()
                        return events
                    continue
                if y1[2] < 0.0:           # reversed before touchdown
                    return self._fail(y1, h, _FELL_BACK, events)
            else:
                if y1[0] >= 0.0:
                    s, yc = crossing(acc, y, y1, h, _behind, _minus_omega)
                    self.offset += s
                    self.y = (0.0, yc[1], yc[2], yc[3])
                    om = yc[2]
                    reason = _TOO_FAST if om > p.max_pitch_rate else H.fell_at_event(self.y)
                    if reason:
                        self._fall(reason, events)
                        self._finish_tick()
                        return events
                    return self._top_reached(om, events)
                if y1[2] <= 0.0:
                    return self._fail(y1, h, _NO_TOP, events)
            reason = H.fell(self.phase, y1)
            if reason:
                return self._fail(y1, h, reason, events)
            self.y = y1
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
        self._td = None
        self.last_step_time = self.time - self.last_top_time
        self.last_top_time = self.time
        self.last_top_rate = pitch_rate
        if self.hooks.top_name:
            setattr(self, self.hooks.top_name, (self.y[1], self.y[3]))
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


class TorsoSimulator(Simulator):
    """1 ms hybrid simulator of the planar walker with a torso (paper Section V)."""

    hooks_class = torso.TorsoHooks


class RollSimulator(Simulator):
    """1 ms hybrid simulator of the 3D compass gait with roll (paper Section IV)."""

    hooks_class = roll.RollHooks


_CLASSES = {cls.hooks_class: cls for cls in (Simulator, TorsoSimulator, RollSimulator)}


def simulator_class(body: str) -> type:
    """The simulator class of a registry body (a new walker's is made from its model's ``HOOKS``)."""
    w = next((w for w in walkers.WALKERS.values() if w.body == body), None)
    if w is None:
        raise ValueError(f"unknown model {body!r}; choose one of: {', '.join(walkers.bodies())}")
    hooks = getattr(w.model_module(), w.hooks)
    if hooks not in _CLASSES:
        _CLASSES[hooks] = type(f"{body.title().replace('-', '')}Simulator", (Simulator,),
                               {"hooks_class": hooks, "__doc__": f"1 ms simulator of {hooks.title}."})
    return _CLASSES[hooks]


def simulator_for(body: str, params=None, **initial) -> Simulator:
    """A simulator of the registry body ``body`` (``walker_sim model:=``), at TOP 0.

    ``initial``: ``initial_pitch_rate`` and the body's extra TOP-0 state
    (``initial_torso_angle``, ``initial_roll``, ...), ``terrain`` for the
    walkers that take it (planar, torso, roll).
    """
    return simulator_class(body)(params, **initial)
