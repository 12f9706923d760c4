"""Planar compass-gait walker with massless legs (paper Section III).

The walker is an inverted pendulum: a point mass ``m`` at the hip on massless
straight legs of length ``l``.  All physics of this walker lives here and is
used by both the 1 ms simulator (:mod:`walker_sim.simulator`) and the DP
solver (:mod:`walker_dp_controller.dp`).

State and action conventions (SI units):

=====  ===============  =========  ==============  ==================================
index  name             unit       range           sign convention
=====  ===============  =========  ==============  ==================================
x[0]   ``theta``        rad        (-pi/2, pi/2)   stance leg from vertical, + = hip
                                                   ahead of the stance foot
x[1]   ``omega``        rad/s      any             d theta / dt, + = walking forward
TOP    ``pitch_rate``   rad/s      [0, 3]          omega when theta = 0 (Poincare state)
u[0]   ``step_angle``   rad        (0, 1)          swing leg relative to stance at
                                                   touchdown (phi in the paper)
u[1]   ``ankle_torque`` N m        [-1, 1]         stance ankle, + accelerates forward
=====  ===============  =========  ==============  ==================================

Hybrid dynamics, named as in the compass-gait literature:

* stance dynamics: ``I theta'' = m g l sin(theta) + tau`` with ``I = m l^2``;
* touchdown guard: ``theta = phi / 2`` (legs symmetric about vertical);
* impact map: the point mass hits a massless rigid leg, so the velocity
  component along the new leg is lost and angular momentum about the new foot
  is conserved: ``omega+ = omega- cos(phi)``, ``theta+ = theta- - phi``;
* energy: ``E = 1/2 I omega^2 + m g l cos(theta)`` (conserved with tau = 0).

The TOP-to-TOP step map uses the energy integral of the stance dynamics with a
constant torque, ``omega(theta)^2 = w^2 + (2/I)(m g l (1 - cos theta) + tau theta)``
where ``w`` is the velocity at theta = 0, and Gauss-Legendre quadrature of
``dt = d theta / omega`` for the step time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, asdict
from typing import NamedTuple

import numpy as np

from .hooks import HipState, SimulatorHooks, Touchdown, height_change, level_guard

# Failure reasons of one step, as small integers so that arrays stay compact.
OK = 0
FELL_BACK = 1      # reversed before touchdown: falls backward over the stance foot
NO_TOP = 2         # after touchdown the hip never reaches the next TOP
TOO_FAST = 3       # next TOP pitch rate above the state range (foot would lift off)
INVALID = 4        # action or state outside its range, or not finite
REASONS = ("ok", "fell_back", "no_top", "too_fast", "invalid")
# On uneven ground (walker_sim.perturbations.Terrain), beyond REASONS:
TRIPPED = 5          # the next foothold is above the swing foot at TOP
MISSED_FOOTHOLD = 6  # the next foothold is below the lowest reach of the swing foot
TERRAIN_REASONS = REASONS + ("tripped", "missed_foothold")
LOST_BALANCE = "lost_balance"   # standing (1 ms standing law): |theta| beyond the simulator's STAND_LIMIT


@dataclass(frozen=True)
class PlanarParams:
    """Physical parameters of the planar walker (paper Section III)."""

    mass: float = 1.0            # kg, point mass at the hip
    leg_length: float = 1.0      # m, massless legs
    gravity: float = 9.81        # m/s^2
    dt: float = 0.001            # s, simulator integration step
    max_pitch_rate: float = 3.0  # rad/s, TOP state range upper bound (foot lift-off)
    max_step_angle: float = 1.0  # rad, exclusive bound (friction cone on landing)
    max_ankle_torque: float = 1.0  # N m, |tau| bound (centre of pressure in a 20 cm foot)

    @property
    def inertia(self) -> float:
        """Moment of inertia about the ankle, kg m^2 (I = m l^2 for a point mass)."""
        return self.mass * self.leg_length ** 2

    def to_dict(self) -> dict:
        return asdict(self)


class StepResult(NamedTuple):
    """Outcome of one TOP-to-TOP step (arrays broadcast from the inputs)."""

    next_pitch_rate: np.ndarray  # rad/s at the next TOP (nan where failed)
    step_time: np.ndarray        # s from TOP to TOP (nan where failed)
    reason: np.ndarray           # int8 failure reason, OK = 0

    @property
    def fell(self) -> np.ndarray:
        return self.reason != OK


# --- hybrid dynamics pieces -------------------------------------------------

def stance_accel(st, tau, p: PlanarParams = PlanarParams()):
    """theta'' of the stance leg from ``st = sin(theta)``: I theta'' = m g l sin(theta) + tau.

    The integrators' form (scalars or arrays): the 1 ms simulator calls it.
    """
    return (p.mass * p.gravity * p.leg_length * st + tau) / p.inertia


def stance_acceleration(theta, tau, p: PlanarParams = PlanarParams()):
    """theta'' of the stance leg: I theta'' = m g l sin(theta) + tau."""
    return stance_accel(np.sin(theta), tau, p)


def touchdown_guard(theta, step_angle):
    """Zero when the swing foot reaches the ground: theta - phi/2."""
    return theta - 0.5 * step_angle


def clearance(step_angle, leg_length=1.0):
    """Swing-foot height at TOP (m) with the legs at inter-leg angle ``phi``: l (1 - cos phi)."""
    return leg_length * (1.0 - np.cos(step_angle))


def touchdown_angle(step_angle, height_change=0.0, leg_length=1.0):
    """Stance angle theta_td (rad) at which the swing foot meets a foothold ``dh`` m higher.

    The touchdown guard on uneven ground: ``phi/2 - asin(dh / (2 l sin(phi/2)))``;
    exactly ``phi/2`` on flat ground; nan where the foothold cannot be reached
    (``|dh| >= l (1 - cos phi)``; derivation in ``docs/planar_model.md``).
    """
    phi = np.asarray(step_angle, dtype=float)
    dh = np.asarray(height_change, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.abs(dh) < clearance(phi, leg_length)
        s = np.where(ok, dh / (2.0 * leg_length * np.sin(0.5 * phi)), 0.0)
        th = 0.5 * phi - np.arcsin(s)
    return np.where(ok, th, np.nan)


def touchdown_angle_scalar(step_angle: float, height_change: float, leg_length: float):
    """Scalar :func:`touchdown_angle`; returns (theta_td, reason) with reason 0, TRIPPED or MISSED_FOOTHOLD."""
    if height_change == 0.0:
        return 0.5 * step_angle, 0
    c = leg_length * (1.0 - math.cos(step_angle))
    if height_change >= c:
        return math.nan, TRIPPED
    if height_change <= -c:
        return math.nan, MISSED_FOOTHOLD
    return 0.5 * step_angle - math.asin(height_change / (2.0 * leg_length * math.sin(0.5 * step_angle))), 0


def impact(theta, omega, step_angle):
    """Impact map at touchdown: returns (theta+, omega+) on the new stance leg.

    The hip velocity ``l omega`` is perpendicular to the old leg; the new leg is
    at angle ``phi`` to it, so only ``l omega cos(phi)`` survives (angular
    momentum of the point mass about the new foot is conserved).
    """
    return theta - step_angle, omega * np.cos(step_angle)


def energy(theta, omega, tau=0.0, p: PlanarParams = PlanarParams()):
    """Mechanical energy (J) about the stance foot; ``-tau theta`` is the torque's potential."""
    return (0.5 * p.inertia * omega ** 2
            + p.mass * p.gravity * p.leg_length * np.cos(theta) - tau * theta)


def swing_hip_angle(theta):
    """Hip pitch angle of the (massless) swing leg relative to the stance leg.

    The paper leaves the swing trajectory unmodelled; for display and the
    ``hip_state`` topic we use the mirror swing: the swing foot at the mirror
    image of the stance foot, so the hip angle is 2 theta.  It equals
    ``phi`` at touchdown and 0 at TOP.
    """
    return 2.0 * theta


def hip_state(theta: float, omega: float, foot_x: float, foot_z: float, leg_length: float) -> HipState:
    """The hip state of a planar stance leg (mirror swing) over a foot at (foot_x, foot_z)."""
    l = leg_length
    s, c = math.sin(theta), math.cos(theta)
    return HipState(theta, omega, swing_hip_angle(theta), 2.0 * omega, foot_x + l * s, foot_z + l * c,
                    l * c * omega, -l * s * omega, foot_x, foot_z)


def speed_squared(w, tau, theta, p: PlanarParams = PlanarParams()):
    """omega(theta)^2 on one stance phase with constant torque and omega(0) = w."""
    k = 2.0 / p.inertia
    mgl = p.mass * p.gravity * p.leg_length
    return w ** 2 + k * (mgl * (1.0 - np.cos(theta)) + tau * theta)


# Gauss-Legendre nodes on [0, 1] for the step-time quadrature.
_GL_N = 24
_gl_x, _gl_w = np.polynomial.legendre.leggauss(_GL_N)
_GL_U = 0.5 * (_gl_x + 1.0)
_GL_W = 0.5 * _gl_w


def _phase_time(w, tau, a, p: PlanarParams):
    """Time to move between theta = 0 and theta = a on one stance phase.

    Substituting theta = a u^2 removes the inverse-square-root singularity
    where omega -> 0 at theta = 0 (starting from standing), so fixed
    Gauss-Legendre quadrature is accurate.  ``a`` may be negative (phase 2).
    """
    w = np.asarray(w, dtype=float)[..., None]
    tau = np.asarray(tau, dtype=float)[..., None]
    a = np.asarray(a, dtype=float)[..., None]
    theta = a * _GL_U ** 2
    e = speed_squared(w, tau, theta, p)
    integrand = 2.0 * np.abs(a) * _GL_U / np.sqrt(np.maximum(e, 1e-300))
    return integrand @ _GL_W


def _min_speed_squared(w, tau, lo, hi, p: PlanarParams):
    """Minimum of omega^2 over theta in [lo, hi] (interior stationary point included)."""
    mgl = p.mass * p.gravity * p.leg_length
    e_lo = speed_squared(w, tau, lo, p)
    e_hi = speed_squared(w, tau, hi, p)
    # d(omega^2)/d theta = 0 where sin(theta) = -tau / (m g l)
    star = -np.arcsin(np.clip(tau / mgl, -1.0, 1.0))
    inside = (star > lo) & (star < hi)
    e_star = np.where(inside, speed_squared(w, tau, star, p), np.inf)
    return np.minimum(np.minimum(e_lo, e_hi), e_star)


def step_map(pitch_rate, step_angle, ankle_torque, p: PlanarParams = PlanarParams(),
             with_time: bool = True) -> StepResult:
    """Vectorised TOP-to-TOP map of the planar walker.

    Arguments broadcast against each other.  Phase 1 runs from theta = 0 to the
    touchdown at phi/2, the impact gives omega+ = omega- cos(phi), and phase 2
    runs from -phi/2 to the next TOP at 0, with the same ankle torque
    throughout.  Returns the next TOP pitch rate, the step time and the
    failure reason for every input.
    """
    w0, phi, tau = np.broadcast_arrays(np.asarray(pitch_rate, dtype=float),
                                       np.asarray(step_angle, dtype=float),
                                       np.asarray(ankle_torque, dtype=float))
    reason = np.zeros(w0.shape, dtype=np.int8)
    valid = (np.isfinite(w0) & np.isfinite(phi) & np.isfinite(tau)
             & (w0 >= 0.0) & (w0 <= p.max_pitch_rate)
             & (phi > 0.0) & (phi < p.max_step_angle)
             & (np.abs(tau) <= p.max_ankle_torque + 1e-12))
    reason[~valid] = INVALID
    w0 = np.where(valid, w0, 0.5)
    phi = np.where(valid, phi, 0.5)
    tau = np.where(valid, tau, 0.0)
    a = 0.5 * phi

    with np.errstate(invalid="ignore", divide="ignore"):
        # Phase 1: omega^2 must stay positive on (0, phi/2].  From standing
        # (w0 = 0) the walker leaves TOP only if the torque pushes it forward.
        # With w0 = 0 and tau > 0 both terms of omega^2 grow from 0, so only
        # a moving start (w0 > 0) can stall inside the phase.
        e1_min = _min_speed_squared(w0, tau, 0.0, a, p)
        fell1 = valid & np.where(w0 == 0.0, tau <= 0.0, e1_min <= 0.0)
        reason[fell1] = FELL_BACK

        w_minus = np.sqrt(np.maximum(speed_squared(w0, tau, a, p), 0.0))
        _, w_plus = impact(a, w_minus, phi)
        # Phase 2 from -phi/2 to 0: omega(theta)^2 = w+^2 + E(theta) - E(-phi/2)
        e_at = speed_squared(0.0, tau, -a, p)
        w2_sq = w_plus ** 2 - e_at
        e2_min = _min_speed_squared(np.sqrt(np.maximum(w2_sq, 0.0)), tau, -a, 0.0, p)
        fell2 = valid & (reason == OK) & ((w2_sq <= 0.0) | (e2_min <= 0.0))
        reason[fell2] = NO_TOP
        w2 = np.sqrt(np.maximum(w2_sq, 0.0))
        fast = valid & (reason == OK) & (w2 > p.max_pitch_rate)
        reason[fast] = TOO_FAST

        ok = reason == OK
        next_rate = np.where(ok, w2, np.nan)
        if with_time:
            t1 = _phase_time(w0, tau, a, p)
            t2 = _phase_time(w2, tau, -a, p)
            step_time = np.where(ok, t1 + t2, np.nan)
        else:
            step_time = np.full(w0.shape, np.nan)
    return StepResult(next_rate, step_time, reason)


def forward_speed(step_angle, step_time, p: PlanarParams = PlanarParams()):
    """Mean forward hip speed over a step, m/s: step length 2 l sin(phi/2) over T."""
    return 2.0 * p.leg_length * np.sin(0.5 * np.asarray(step_angle)) / np.asarray(step_time)


# --- the 1 ms simulator's hooks -------------------------------------------------

def foothold_touchdown(sim, leg_length: float) -> Touchdown:
    """The touchdown of the current step of a walker with massless planar legs (planar, torso).

    ``theta = phi/2`` on flat ground (``sim.terrain`` None); on terrain the
    guard ``theta = theta_td`` of :func:`touchdown_angle_scalar` for the
    foothold ``dh = hooks.height_change(sim)`` above the stance foot, or the
    fall (``tripped`` / ``missed_foothold``) of a foothold out of reach.
    """
    if sim.terrain is None:
        return level_guard(0.5 * sim.step_angle)
    th, reason = touchdown_angle_scalar(sim.step_angle, height_change(sim), leg_length)
    return Touchdown(None, None, None, fall=TERRAIN_REASONS[reason]) if reason else level_guard(th)


def landing_foot(sim, theta: float, leg_length: float) -> tuple:
    """(foot_x, foot_y, foot_z) of the new stance foot of a planar step landing at stance angle ``theta``.

    The swing foot is ``l (sin theta + sin(phi - theta))`` ahead of the
    stance foot and ``dh`` above it; on flat ground (theta = phi/2) the step
    length ``2 l sin(phi/2)``.
    """
    l, phi = leg_length, sim.step_angle
    if sim.terrain is None:
        return sim.foot_x + 2.0 * l * math.sin(0.5 * phi), sim.foot_y, sim.foot_z
    return (sim.foot_x + l * (math.sin(theta) + math.sin(phi - theta)), sim.foot_y,
            sim.foot_z + height_change(sim))


class PlanarHooks(SimulatorHooks):
    """The planar walker in the 1 ms simulator core: no second coordinate; terrain and standing."""

    params_type = PlanarParams
    title = "the planar walker"
    can_stand = True
    terrain = True
    reasons = TERRAIN_REASONS

    def accel(self, tau, step_angle, action):
        """:func:`stance_accel` with its constants bound (the same operations; a test checks it)."""
        p, sin = self.p, math.sin
        mgl, inertia = p.mass * p.gravity * p.leg_length, p.inertia

        def acc(y):
            return (mgl * sin(y[0]) + tau) / inertia, 0.0
        return acc

    def touchdown(self, sim) -> Touchdown:
        """theta = phi/2 on flat ground; on terrain, the foothold's touchdown angle (or a fall)."""
        return foothold_touchdown(sim, self.p.leg_length)

    def impact(self, sim, y, td):
        th_p, om_p = impact(y[0], y[2], sim.step_angle)
        return (float(th_p), 0.0, float(om_p), 0.0), landing_foot(sim, y[0], self.p.leg_length)

    def push(self, y, impulse, lateral):
        """``delta omega = J cos(theta) / (m l)`` (docs/planar_model.md, "Terrain and pushes")."""
        p = self.p
        d = impulse * math.cos(y[0]) / (p.mass * p.leg_length)
        return (y[0], y[1], y[2] + d, y[3]), d, 0.0

    def hip_state(self, sim) -> HipState:
        return hip_state(sim.theta, sim.omega, sim.foot_x, sim.foot_z, self.p.leg_length)


HOOKS = PlanarHooks
