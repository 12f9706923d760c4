"""Stateful 1 ms simulator core of the 3D walker with roll (no ROS in here).

Same contract as :class:`walker_sim.simulator.Simulator` (which it extends):
RK4 on a fixed 1 ms grid, touchdown and TOP located inside a tick by Newton
iteration on the RK4 trajectory, ``advance`` stopping exactly at a TOP.  The
state adds the stance roll angle and rate; the action adds the lateral foot
placement ``step_roll``.  The dynamics are those of
:mod:`walker_sim.models.roll` (the DP's step map), evaluated in scalar form.

World frame of the positions: x forward, y to the right, z up (+ y is the
paper's + roll side).  Stance legs alternate left and right in name only
(``stance_side``, for display): the model has no hip width and identical
legs, so the dynamics and the policy are the same for both (see
``docs/roll_model.md``).

Usage::

    sim = RollSimulator()                      # standing at TOP, upright
    sim.reset(pitch_rate=0.9, roll=0.05, roll_rate=-0.1)
    sim.set_action(step_angle, ankle_torque, step_roll)
    while True:
        events = sim.advance()
        if sim.awaiting_action: ...            # answer the TOP; sim.last_top_roll = (roll, rate)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .models import roll
from .models.roll import RollParams
from .simulator import Event, HipState, Simulator


@dataclass
class RollHipState(HipState):
    """HipState plus roll (angles from vertical; + roll and + y = to the right)."""

    stance_roll: float = 0.0       # rad, hip to the right of the stance foot when +
    stance_roll_rate: float = 0.0  # rad/s
    hip_roll: float = 0.0          # rad, swing-leg roll hip angle (display ramp to step_roll)
    hip_y: float = 0.0             # m, lateral hip position, + right
    hip_vy: float = 0.0            # m/s, lateral hip velocity, + right
    foot_y: float = 0.0            # m, lateral stance foot position, + right


class RollSimulator(Simulator):
    """1 ms hybrid simulator of the 3D compass gait with roll."""

    lateral_pushes = True

    def __init__(self, params: RollParams = RollParams(), initial_pitch_rate: float = 0.0,
                 initial_roll: float = 0.0, initial_roll_rate: float = 0.0):
        self.params = params
        self.reset(initial_pitch_rate, initial_roll, initial_roll_rate)

    # -- state ----------------------------------------------------------------
    def reset(self, pitch_rate: float = 0.0, roll: float = 0.0, roll_rate: float = 0.0) -> None:
        """Back to TOP over a foot at (0, 0): pitch rate in [0, 3] rad/s, roll and rate in range."""
        p = self.params
        if not (math.isfinite(roll) and abs(roll) <= p.max_roll):
            raise ValueError(f"initial roll must be in [-{p.max_roll}, {p.max_roll}] rad, got {roll!r}")
        if not (math.isfinite(roll_rate) and abs(roll_rate) <= p.max_roll_rate):
            raise ValueError(f"initial roll rate must be in [-{p.max_roll_rate}, {p.max_roll_rate}] rad/s, "
                             f"got {roll_rate!r}")
        super().reset(pitch_rate)
        self.phi = float(roll)
        self.rho = float(roll_rate)
        self.foot_y = 0.0
        self.step_roll = 0.0
        self.stance_side = "right"     # name only: which foot is down (alternates at touchdown)
        self.last_top_roll = (self.phi, self.rho)

    def set_action(self, step_angle: float, ankle_torque: float, step_roll: float = 0.0) -> None:
        """Apply a step command from now until the next TOP. Raises ValueError if out of range.

        ``step_roll`` (rad, |.| <= 0.5): swing roll hip angle at touchdown, + = foot to the right.
        """
        p = self.params
        if not (math.isfinite(step_roll) and abs(step_roll) <= p.max_step_roll + 1e-9):
            raise ValueError(f"step_roll must be in [-{p.max_step_roll}, {p.max_step_roll}] rad, "
                             f"got {step_roll!r}")
        super().set_action(step_angle, ankle_torque)
        self.step_roll = max(-p.max_step_roll, min(p.max_step_roll, float(step_roll)))

    def request_stop(self, step_angle, ankle_torque, law) -> None:
        raise ValueError("stopping and standing are not available for the walker with roll")

    def hip_state(self) -> RollHipState:
        p = self.params
        l = p.leg_length
        th, ph, om, rh = self.theta, self.phi, self.omega, self.rho
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        vx = l * ct * om
        vy = l * (cp * ct * rh - st * sp * om)
        vz = -l * (st * cp * om + ct * sp * rh)
        return RollHipState(th, om, 2.0 * th, 2.0 * om, self.foot_x + l * st, l * ct * cp, vx, vz,
                            self.foot_x, stance_roll=ph, stance_roll_rate=rh,
                            hip_roll=float(roll.swing_hip_roll(th, self.step_angle, self.step_roll)),
                            hip_y=self.foot_y + l * ct * sp, hip_vy=vy, foot_y=self.foot_y)

    def _balanced_at_top(self) -> bool:
        """Upright at TOP, at rest, with no torque: nothing moves."""
        return (self.phase == 1 and self.theta == 0.0 and self.omega == 0.0 and self.phi == 0.0
                and self.rho == 0.0 and self.ankle_torque == 0.0)

    # -- perturbations --------------------------------------------------------
    def _push_state(self, impulse: float, lateral: float) -> tuple:
        d_omega, d_rho = roll.push_velocity_change(self.theta, self.phi, impulse, lateral, self.params)
        self.omega += float(d_omega)
        self.rho += float(d_rho)
        return float(d_omega), float(d_rho)

    def _theta_after(self, h: float) -> float:
        return self._rk4r((self.theta, self.phi, self.omega, self.rho), h)[0]

    def _time_to_theta(self, h: float, target: float) -> float:
        return self._cross((self.theta, self.phi, self.omega, self.rho), h,
                           lambda z: z[0] - target, lambda z: z[2])[0]

    # -- integration ----------------------------------------------------------
    def _acc(self, th, ph, om, rh):
        return roll._accel(math.sin(th), math.cos(th), math.sin(ph), math.cos(ph), om, rh,
                           self.ankle_torque, self.params)

    def _rk4r(self, y, h):
        th, ph, om, rh = y
        a1, b1 = self._acc(th, ph, om, rh)
        hh = 0.5 * h
        om2, rh2 = om + hh * a1, rh + hh * b1
        a2, b2 = self._acc(th + hh * om, ph + hh * rh, om2, rh2)
        om3, rh3 = om + hh * a2, rh + hh * b2
        a3, b3 = self._acc(th + hh * om2, ph + hh * rh2, om3, rh3)
        om4, rh4 = om + h * a3, rh + h * b3
        a4, b4 = self._acc(th + h * om3, ph + h * rh3, om4, rh4)
        h6 = h / 6.0
        return (th + h6 * (om + 2.0 * (om2 + om3) + om4), ph + h6 * (rh + 2.0 * (rh2 + rh3) + rh4),
                om + h6 * (a1 + 2.0 * (a2 + a3) + a4), rh + h6 * (b1 + 2.0 * (b2 + b3) + b4))

    def _guard(self, y):
        return float(roll.touchdown_guard(y[0], y[1], self.step_angle, self.step_roll))

    def _guard_rate(self, y):
        A, B, C = roll.guard_coefficients(self.step_angle, self.step_roll)
        th, ph, om, rh = y
        lin = A * math.cos(th) - B * math.sin(th)
        return (math.cos(ph) * (-A * math.sin(th) - B * math.cos(th)) * om
                - (math.sin(ph) * lin + C * math.cos(ph)) * rh)

    def _cross(self, y0, h, f, df):
        """Time s in (0, h] where f(RK4 state) = 0 (Newton from the linear guess) and the state there."""
        y1 = self._rk4r(y0, h)
        f0, f1 = f(y0), f(y1)
        s = h * f0 / (f0 - f1) if f0 != f1 else h
        s = min(max(s, 0.0), h)
        for _ in range(8):
            y = self._rk4r(y0, s)
            d = df(y)
            if d == 0.0:
                break
            s_new = min(max(s - f(y) / d, 0.0), h)
            if abs(s_new - s) < 1e-13:
                s = s_new
                break
            s = s_new
        return s, self._rk4r(y0, s)

    def _set(self, y):
        self.theta, self.phi, self.omega, self.rho = y

    def _fail(self, y1, h, code, events):
        self._set(y1)
        self.offset += h
        self._fall(roll.REASONS[code], events)
        self._finish_tick()
        return events

    def advance(self) -> list:
        """Integrate to the next 1 ms boundary, or stop early exactly at a TOP.

        Events and failure reasons as :meth:`Simulator.advance`, plus
        ``fell_sideways`` (|roll| >= ``fall_roll`` at touchdown or TOP, or the
        hip nearly on the ground sideways) and ``no_touchdown``
        (the swing foot is below the ground at TOP or never lands).
        """
        events: list = []
        if self.fallen:
            self._finish_tick()
            return events
        p = self.params
        if self._balanced_at_top() and not self._pushes:
            self._finish_tick()   # time passes, nothing moves
            return events
        while True:
            h = p.dt - self.offset
            if h <= 1e-15:
                self._finish_tick()
                return events
            cut = self._cut_at_push(h, 0.5 * self.step_angle if self.phase == 1 else None)
            if cut is None:
                continue                      # a push fired at this instant
            h, fire = cut
            if self._balanced_at_top():
                if self._wait_for_push(h, fire):
                    continue
                return events
            y = (self.theta, self.phi, self.omega, self.rho)
            if self.phase == 1 and self.theta == 0.0 and self._guard(y) <= 0.0:
                return self._fail(y, h, roll.NO_TOUCHDOWN, events)   # the swing foot would scuff
            y1 = self._rk4r(y, h)
            if self.phase == 1:
                if self._guard(y1) <= 0.0 and self.omega >= 0.0:
                    s, yc = self._cross(y, h, self._guard, self._guard_rate)
                    if abs(yc[1]) >= p.fall_roll:
                        return self._fail(yc, s, roll.FELL_SIDEWAYS, events)
                    self.offset += s
                    self._touchdown(yc)
                    events.append(Event("touchdown", self.time, self.step, self.omega))
                    continue
                if y1[2] <= 0.0 or y1[0] < -1e-12:
                    return self._fail(y1, h, roll.FELL_BACK, events)
                if y1[0] > p.max_touchdown_pitch:
                    return self._fail(y1, h, roll.NO_TOUCHDOWN, events)
            else:
                if y1[0] >= 0.0:
                    s, yc = self._cross(y, h, lambda z: z[0], lambda z: z[2])
                    self.offset += s
                    self._set((0.0, yc[1], yc[2], yc[3]))
                    om = yc[2]
                    if om > p.max_pitch_rate or abs(yc[1]) >= p.fall_roll:
                        code = roll.TOO_FAST if om > p.max_pitch_rate else roll.FELL_SIDEWAYS
                        self._fall(roll.REASONS[code], events)
                        self._finish_tick()
                        return events
                    self.last_top_roll = (self.phi, self.rho)
                    return self._top_reached(om, events)
                if y1[2] <= 0.0:
                    return self._fail(y1, h, roll.NO_TOP, events)
            if abs(y1[1]) >= roll.RUNAWAY_ROLL:
                return self._fail(y1, h, roll.FELL_SIDEWAYS, events)
            self._set(y1)
            if fire is not None:
                self.offset += h
                self._fire(fire)
                continue
            self._finish_tick()
            return events

    def _touchdown(self, yc):
        p = self.params
        l = p.leg_length
        th, ph, om, rh = yc
        hx = self.foot_x + l * math.sin(th)
        hy = self.foot_y + l * math.cos(th) * math.sin(ph)
        th_p, ph_p, om_p, rh_p = (float(v) for v in roll.impact(th, ph, om, rh, self.step_angle,
                                                                self.step_roll, p))
        self.foot_x = hx - l * math.sin(th_p)
        self.foot_y = hy - l * math.cos(th_p) * math.sin(ph_p)
        self._set((th_p, ph_p, om_p, rh_p))
        self.phase = 2
        self.stance_side = "left" if self.stance_side == "right" else "right"
