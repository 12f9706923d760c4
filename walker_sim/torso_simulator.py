"""Stateful 1 ms simulator core of the walker with a torso (no ROS in here).

Same contract as :class:`walker_sim.simulator.Simulator` (which it extends):
RK4 on a fixed 1 ms grid, touchdown and TOP located inside a tick by Newton
iteration on the RK4 trajectory, ``advance`` stopping exactly at a TOP.  The
state adds the torso angle and rate; the action adds the torso target of the
PD servo on the hip torque.  The dynamics are those of
:mod:`walker_sim.models.torso` (the DP's step map), evaluated in scalar form.

Usage::

    sim = TorsoSimulator()                         # standing at TOP, torso vertical
    sim.set_action(step_angle, ankle_torque, torso_target)
    while True:
        events = sim.advance()
        if sim.awaiting_action: ...                # answer the TOP
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .models import torso
from .models.torso import TorsoParams
from .simulator import Event, HipState, Simulator


@dataclass
class TorsoHipState(HipState):
    """HipState plus the torso (angles from vertical, + forward)."""

    torso_pitch: float = 0.0       # rad
    torso_pitch_rate: float = 0.0  # rad/s
    hip_torque: float = 0.0        # N m, servo torque on the torso (+ forward)


class TorsoSimulator(Simulator):
    """1 ms hybrid simulator of the planar walker with a torso."""

    def __init__(self, params: TorsoParams = TorsoParams(), initial_pitch_rate: float = 0.0,
                 initial_torso_angle: float = 0.0, initial_torso_rate: float = 0.0):
        self.params = params
        self.reset(initial_pitch_rate, initial_torso_angle, initial_torso_rate)

    # -- state ----------------------------------------------------------------
    def reset(self, pitch_rate: float = 0.0, torso_angle: float = 0.0, torso_rate: float = 0.0) -> None:
        """Back to TOP over a foot at x = 0 (0 pitch rate = standing), torso as given."""
        p = self.params
        if not (math.isfinite(torso_angle) and abs(torso_angle) <= p.max_torso_angle):
            raise ValueError(f"initial torso angle must be in [-{p.max_torso_angle}, {p.max_torso_angle}] rad, "
                             f"got {torso_angle!r}")
        if not math.isfinite(torso_rate):
            raise ValueError(f"initial torso rate must be finite, got {torso_rate!r}")
        super().reset(pitch_rate)
        self.psi = float(torso_angle)
        self.nu = float(torso_rate)
        self.torso_target = float(torso_angle)
        self.last_top_torso = (self.psi, self.nu)

    def set_action(self, step_angle: float, ankle_torque: float, torso_target: float = 0.0) -> None:
        """Apply a step command from now until the next TOP. Raises ValueError if out of range."""
        p = self.params
        if not (math.isfinite(torso_target) and abs(torso_target) <= p.max_torso_angle):
            raise ValueError(f"torso_target must be in [-{p.max_torso_angle}, {p.max_torso_angle}] rad, "
                             f"got {torso_target!r}")
        super().set_action(step_angle, ankle_torque)
        self.torso_target = float(torso_target)

    @property
    def hip_torque(self) -> float:
        if self.params.degenerate:
            return 0.0
        return torso.hip_torque(self.psi, self.nu, self.torso_target, self.params)

    def hip_state(self) -> TorsoHipState:
        base = super().hip_state()
        return TorsoHipState(**base.__dict__, torso_pitch=self.psi, torso_pitch_rate=self.nu,
                             hip_torque=self.hip_torque)

    def _balanced_at_top(self) -> bool:
        """At TOP, at rest, with the torso at rest on its target and no torque: nothing moves."""
        return (self.phase == 1 and self.theta == 0.0 and self.omega == 0.0 and self.nu == 0.0
                and self.psi == self.torso_target
                and self._acc(self.theta, self.psi, self.omega, self.nu)[0] == 0.0)

    # -- perturbations --------------------------------------------------------
    def _push_state(self, impulse: float, lateral: float) -> tuple:
        d_omega, d_nu = torso.push_velocity_change(self.theta, self.psi, impulse, self.params)
        self.omega += float(d_omega)
        self.nu += float(d_nu)
        return float(d_omega), 0.0

    def _theta_after(self, h: float) -> float:
        return self._rk4t((self.theta, self.psi, self.omega, self.nu), h)[0]

    def _time_to_theta(self, h: float, target: float) -> float:
        return self._crossing_t((self.theta, self.psi, self.omega, self.nu), h, target)[0]

    # -- integration ----------------------------------------------------------
    def _acc(self, th, ps, om, nu):
        return torso._accel(math.sin(th), math.cos(th), math.sin(ps), math.cos(ps), ps, om, nu,
                            self.ankle_torque, self.torso_target, self.params)

    def _rk4t(self, y, h):
        th, ps, om, nu = y
        a1, b1 = self._acc(th, ps, om, nu)
        hh = 0.5 * h
        om2, nu2 = om + hh * a1, nu + hh * b1
        a2, b2 = self._acc(th + hh * om, ps + hh * nu, om2, nu2)
        om3, nu3 = om + hh * a2, nu + hh * b2
        a3, b3 = self._acc(th + hh * om2, ps + hh * nu2, om3, nu3)
        om4, nu4 = om + h * a3, nu + h * b3
        a4, b4 = self._acc(th + h * om3, ps + h * nu3, om4, nu4)
        h6 = h / 6.0
        return (th + h6 * (om + 2.0 * (om2 + om3) + om4), ps + h6 * (nu + 2.0 * (nu2 + nu3) + nu4),
                om + h6 * (a1 + 2.0 * (a2 + a3) + a4), nu + h6 * (b1 + 2.0 * (b2 + b3) + b4))

    def _crossing_t(self, y0, h, target):
        """Time s in (0, h] at which theta reaches ``target`` and the RK4 state there."""
        y1 = self._rk4t(y0, h)
        s = h * (target - y0[0]) / (y1[0] - y0[0]) if y1[0] != y0[0] else h
        s = min(max(s, 0.0), h)
        for _ in range(6):
            y = self._rk4t(y0, s)
            if y[2] == 0.0:
                break
            s_new = min(max(s - (y[0] - target) / y[2], 0.0), h)
            if abs(s_new - s) < 1e-13:
                s = s_new
                break
            s = s_new
        return s, self._rk4t(y0, s)

    def _set(self, y):
        self.theta, self.psi, self.omega, self.nu = y

    def advance(self) -> list:
        """Integrate to the next 1 ms boundary, or stop early exactly at a TOP.

        Events and failure reasons as :meth:`Simulator.advance`, plus
        ``torso_fell`` when the torso reaches the horizontal.
        """
        events: list = []
        if self.fallen:
            self._finish_tick()
            return events
        p = self.params
        if self._balanced_at_top() and not self._pushes:
            self._finish_tick()       # time passes, nothing moves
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
            y = (self.theta, self.psi, self.omega, self.nu)
            y1 = self._rk4t(y, h)
            if self.phase == 1:
                target = 0.5 * self.step_angle
                if y1[0] >= target and self.omega >= 0.0:
                    s, yc = self._crossing_t(y, h, target)
                    self.offset += s
                    th, om, ps, nu = torso.impact(yc[0], yc[2], yc[1], yc[3], self.step_angle, p)
                    self._set((th, ps, om, nu))
                    self.foot_x += 2.0 * p.leg_length * math.sin(0.5 * self.step_angle)
                    self.phase = 2
                    events.append(Event("touchdown", self.time, self.step, self.omega))
                    continue
                if y1[2] <= 0.0 or y1[0] < -1e-12:
                    self._set(y1)
                    self.offset += h
                    self._fall(torso.REASONS[torso.FELL_BACK], events)
                    self._finish_tick()
                    return events
            else:
                if y1[0] >= 0.0:
                    s, yc = self._crossing_t(y, h, 0.0)
                    self.offset += s
                    self._set((0.0, yc[1], yc[2], yc[3]))
                    om = yc[2]
                    if om > p.max_pitch_rate:
                        self._fall(torso.REASONS[torso.TOO_FAST], events)
                        self._finish_tick()
                        return events
                    self.last_top_torso = (self.psi, self.nu)
                    return self._top_reached(om, events)
                if y1[2] <= 0.0:
                    self._set(y1)
                    self.offset += h
                    self._fall(torso.REASONS[torso.NO_TOP], events)
                    self._finish_tick()
                    return events
            self._set(y1)
            if abs(self.psi) >= 0.5 * math.pi:
                self.offset += h
                self._fall(torso.REASONS[torso.TORSO_FELL], events)
                self._finish_tick()
                return events
            if fire is not None:
                self.offset += h
                self._fire(fire)
                continue
            self._finish_tick()
            return events
