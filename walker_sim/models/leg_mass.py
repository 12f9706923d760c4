"""Planar compass gait with leg mass and a hip servo (the paper's walker as ``leg_mass -> 0``).

A hip point mass ``m_H = 1 kg`` on two straight legs of length ``l = 1 m``;
each leg carries a point mass ``m`` (``leg_mass``, default 0.1 kg) at
``b = 0.5 m`` from the hip (``leg_mass_distance``); ``g = 9.81``; point feet;
1 ms RK4.  The ankle torque is the paper's (held from TOP to TOP, |tau| <= 1
N m); a hip torque ``u`` between the legs comes from a PD servo that drives
the swing leg to the commanded step angle.  All physics of this walker lives
here and is used by the 1 ms simulator (through :class:`LegMassHooks`) and by
the DP (:mod:`walker_dp_controller.problems.leg_mass`).  Derivations and
measurements: ``docs/leg_mass_model.md``.

=====  ================  ======  ===============  =========================================
index  name              unit    range            sign convention
=====  ================  ======  ===============  =========================================
q[0]   ``theta``         rad     (-pi/2, pi/2)    stance leg from vertical, + = hip ahead
                                                  of the stance foot
q[1]   ``alpha``         rad     any              swing leg relative to the stance leg
                                                  (hip angle), + = swing foot ahead;
                                                  the swing leg's own angle is theta - alpha
q'[0]  ``omega``         rad/s   any              d theta / dt
q'[1]  ``alpha_rate``    rad/s   any              d alpha / dt
TOP    ``pitch_rate``    rad/s   [0, 3]           omega when theta = 0 (Poincare state)
TOP    ``swing_angle``   rad     [-1, 1]          alpha at TOP (Poincare state)
TOP    ``swing_rate``    rad/s   [-10, 10]        alpha_rate at TOP (Poincare state)
u[0]   ``step_angle``    rad     (0, 1)           the servo's target hip angle phi (the
                                                  paper's step angle)
u[1]   ``ankle_torque``  N m     [-1, 1]          stance ankle, + accelerates forward
=====  ================  ======  ===============  =========================================

Hybrid dynamics, with ``C = cos(alpha)``, ``S = sin(alpha)``, the swing leg's
angle ``theta_s = theta - alpha`` and its rate ``omega_s = omega - alpha_rate``:

* hip servo ``u = P (phi - alpha) - D alpha_rate``, clipped to
  ``|u| <= max_hip_torque`` (10 N m): ``P = 20 N m/rad`` and ``D = 2 sqrt(P m b^2)``
  (critically damped on the swing leg's inertia ``m b^2`` about the hip; 1.41
  N m s/rad at 0.1 kg), so the servo's bandwidth ``sqrt(P / (m b^2))`` grows
  as the leg gets lighter (28 rad/s at 0.1 kg, 283 rad/s at 1 g) and the
  swing leg tracks ``phi`` instantly in the limit; ``u`` drives alpha up (the
  swing foot forward) and its reaction, ``+u`` on theta, acts on the stance leg;
* Lagrange's equations in the absolute angles (theta, theta_s)::

      M11 theta'' + M12 theta_s'' = tau + u + G1 sin(theta) + m l b S omega_s^2
      M12 theta'' + M22 theta_s'' = -u - m g b sin(theta_s) - m l b S omega^2

  with ``M11 = (m_H + m) l^2 + m (l - b)^2``, ``M12 = -m l b C``, ``M22 = m b^2``,
  ``G1 = g ((m_H + m) l + m (l - b))``;
* touchdown: the swing foot's height ``l (cos theta - cos theta_s)`` reaches 0
  ahead of the stance foot, ``alpha = 2 theta`` with ``alpha > 0``.  As in the
  compass-gait literature the swing foot is allowed through the ground while
  it swings past the stance leg (scuffing ignored): the guard ``alpha - 2 theta``
  is armed once it is positive after TOP (the foot above the ground ahead) and
  touchdown is its next crossing to 0;
* impact (Goswami et al. 1998): the legs swap; the angular momentum of the
  whole walker about the new foot and that of the trailing leg about the hip
  are conserved (:func:`impact`); ``theta+ = theta- - alpha-``, ``alpha+ = -alpha-``;
* energy ``E = T + V - tau theta`` (conserved with the servo off and tau const).

As ``leg_mass -> 0`` the stance dynamics tend to the paper's
``m_H l^2 theta'' = m_H g l sin(theta) + tau``, the impact to
``omega+ = omega- cos(alpha)`` and the swing leg reaches ``phi`` long before
touchdown, so the step map tends to the planar walker's (tested at 1 g against
:mod:`walker_sim.models.planar`); ``leg_mass = 0`` itself is refused (that
walker is ``planar``).  The angular momentum about the stance foot is
``I omega + m b (l - b) alpha_rate`` near TOP: a forward swing from rest
turns the stance leg back, so this walker stands at TOP 0 on its stance leg
with the other leg held forward (``standing_swing_angle``), not legs together.

The TOP-to-TOP step map integrates the same equations with the same 1 ms
RK4, vectorised over trajectories, and places touchdown and TOP inside a step
by cubic Hermite interpolation.  The servo's target is the step angle, so no
part of a step is shared between actions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import planar
from .hermite import _hermite, _hermite_cross
from .hooks import HipState, SimulatorHooks, Touchdown, within
from .planar import FELL_BACK, INVALID, NO_TOP, OK, TOO_FAST  # noqa: F401  (re-exported)
from .planar import PlanarParams, StepResult
from .planar import forward_speed  # noqa: F401  (2 l sin(phi/2) / T, the cost's estimate)

NO_TOUCHDOWN = 5   # the swing foot has not landed by the time theta passes max_touchdown_pitch
REASONS = planar.REASONS + ("no_touchdown",)


@dataclass(frozen=True)
class LegMassParams:
    """Physical parameters, servo and ranges of the compass gait with leg mass."""

    hip_mass: float = 1.0             # kg, point mass at the hip
    leg_mass: float = 0.1             # kg, point mass on each leg
    leg_mass_distance: float = 0.5    # m, from the hip to a leg's point mass (b)
    leg_length: float = 1.0           # m
    gravity: float = 9.81             # m/s^2
    dt: float = 0.001                 # s, integration step
    hip_kp: float = 20.0              # N m/rad, P gain of the hip servo
    hip_damping: float = 1.0          # damping ratio z of the hip servo on the swing leg (D gain below)
    max_hip_torque: float = 10.0      # N m, |u| bound of the hip servo
    max_pitch_rate: float = 3.0       # rad/s, TOP pitch-rate range [0, 3] (foot lift-off above)
    max_swing_angle: float = 1.0      # rad, |alpha| range of the TOP state (validation)
    max_swing_rate: float = 10.0      # rad/s, |alpha_rate| range of the TOP state (validation)
    max_step_angle: float = 1.0       # rad, exclusive bound of the step angle (friction cone)
    max_ankle_torque: float = 1.0     # N m, |tau| bound (centre of pressure in a 20 cm foot)
    max_step_time: float = 4.0        # s, a step that has not reached TOP by then is NO_TOP
    max_touchdown_pitch: float = 0.75  # rad, stance pitch by which the swing foot must land
    standing_swing_angle: float = 0.85  # rad, alpha at TOP 0: standing on the stance leg, the other held forward

    def __post_init__(self):
        if not (self.leg_mass > 0.0 and 0.0 < self.leg_mass_distance <= self.leg_length):
            raise ValueError("leg_mass must be > 0 kg (the paper's massless legs are the planar walker) and "
                             f"0 < leg_mass_distance <= leg_length, got {self.leg_mass}, {self.leg_mass_distance}")

    @property
    def leg_inertia(self) -> float:
        """m b^2, kg m^2: a leg's inertia about the hip."""
        return self.leg_mass * self.leg_mass_distance ** 2

    @property
    def hip_frequency(self) -> float:
        """rad/s, the servo's natural frequency on the swing leg, ``sqrt(P / (m b^2))`` (-> inf as m -> 0)."""
        return math.sqrt(self.hip_kp / self.leg_inertia)

    @property
    def hip_kd(self) -> float:
        """D gain of the hip servo, N m s/rad: ``2 z sqrt(P m b^2)`` (z = 1: critically damped)."""
        return 2.0 * self.hip_damping * math.sqrt(self.hip_kp * self.leg_inertia)

    @property
    def inertia(self) -> float:
        """M11, kg m^2: the stance leg's inertia about the foot with the swing leg's mass at the hip."""
        m, l, b = self.leg_mass, self.leg_length, self.leg_mass_distance
        return (self.hip_mass + m) * l * l + m * (l - b) ** 2

    def planar(self) -> PlanarParams:
        """The paper's walker this one tends to as ``leg_mass -> 0``."""
        return PlanarParams(mass=self.hip_mass, leg_length=self.leg_length, gravity=self.gravity, dt=self.dt,
                            max_pitch_rate=self.max_pitch_rate, max_step_angle=self.max_step_angle,
                            max_ankle_torque=self.max_ankle_torque)

    to_dict = PlanarParams.to_dict


class LegMassStepResult(NamedTuple):
    """Outcome of one TOP-to-TOP step (arrays shaped like the broadcast inputs)."""

    next_pitch_rate: np.ndarray   # rad/s at the next TOP (nan where failed)
    next_swing_angle: np.ndarray  # rad, alpha at the next TOP (nan where failed)
    next_swing_rate: np.ndarray   # rad/s, alpha_rate at the next TOP (nan where failed)
    step_time: np.ndarray         # s from TOP to TOP (nan where failed)
    hip_work: np.ndarray          # J, integral of |u alpha_rate| over the step (nan where failed)
    reason: np.ndarray            # int8 failure reason, OK = 0
    step_length: np.ndarray       # m, stance foot to the new stance foot, ``2 l sin(alpha/2)`` at touchdown
                                  # (the servo may not have reached the step angle: alpha <= phi)

    fell = StepResult.fell


# --- hybrid dynamics pieces ----------------------------------------------------

def hip_torque(alpha, alpha_rate, step_angle, p: LegMassParams = LegMassParams()):
    """The hip servo's torque u (N m), + drives the swing foot forward: ``P (phi - alpha) - D alpha_rate``, clipped."""
    u = p.hip_kp * (step_angle - alpha) - p.hip_kd * alpha_rate
    lim = p.max_hip_torque
    if isinstance(u, float):                    # the 1 ms simulator's scalars
        return min(max(u, -lim), lim)
    return np.clip(u, -lim, lim)


def stance_accel(st, ct, sa, ca, alpha, om, ar, tau, step_angle, p: LegMassParams):
    """(theta'', alpha'') from the sines and cosines of theta and alpha (scalars or arrays).

    The integrators' form of the stance dynamics: the 1 ms simulator and the
    vectorised step map both call it.  The second equation is divided by
    ``m``, so the form stays well conditioned for light legs.
    """
    m, l, b, g = p.leg_mass, p.leg_length, p.leg_mass_distance, p.gravity
    mh = p.hip_mass
    m11 = (mh + m) * l * l + m * (l - b) ** 2
    g1 = g * ((mh + m) * l + m * (l - b))
    ub = hip_torque(alpha, ar, step_angle, p) * (1.0 / m)     # u / m
    ss = st * ca - ct * sa                         # sin(theta_s)
    os_ = om - ar                                  # omega_s
    b1 = tau + m * ub + g1 * st + (m * l * b) * sa * (os_ * os_)
    b2m = -ub - (g * b) * ss - (l * b) * sa * (om * om)   # (second right-hand side) / m
    inv = 1.0 / (m11 - (m * l * l) * (ca * ca))
    a_th = (b1 + ((m * l) / b) * ca * b2m) * inv
    a_ths = (m11 * b2m + (l * b) * ca * b1) * inv * (1.0 / (b * b))
    return a_th, a_th - a_ths


def stance_acceleration(theta, alpha, omega, alpha_rate, tau, step_angle, p: LegMassParams = LegMassParams()):
    """(theta'', alpha'') of the stance dynamics with the hip servo and the ankle torque."""
    theta, alpha = np.asarray(theta, dtype=float), np.asarray(alpha, dtype=float)
    return stance_accel(np.sin(theta), np.cos(theta), np.sin(alpha), np.cos(alpha), alpha,
                        np.asarray(omega, dtype=float), np.asarray(alpha_rate, dtype=float), tau, step_angle, p)


def touchdown_guard(theta, alpha):
    """``alpha - 2 theta``: positive while the swing foot is above the ground ahead, 0 at touchdown."""
    return alpha - 2.0 * theta


def swing_foot_height(theta, alpha, p: LegMassParams = LegMassParams()):
    """Height (m) of the swing foot above the stance foot: ``l (cos theta - cos(theta - alpha))``."""
    return p.leg_length * (np.cos(theta) - np.cos(np.asarray(theta) - alpha))


def mass_matrix(alpha, p: LegMassParams = LegMassParams()):
    """(M11, M12, M22) of the kinetic energy in the absolute angles (theta, theta_s)."""
    m, l, b = p.leg_mass, p.leg_length, p.leg_mass_distance
    return p.inertia, -m * l * b * np.cos(alpha), m * b * b


def kinetic_energy(theta, alpha, omega, alpha_rate, p: LegMassParams = LegMassParams()):
    m11, m12, m22 = mass_matrix(alpha, p)
    os_ = np.asarray(omega) - alpha_rate
    return 0.5 * m11 * omega ** 2 + m12 * omega * os_ + 0.5 * m22 * os_ ** 2


def energy(theta, alpha, omega, alpha_rate, tau=0.0, p: LegMassParams = LegMassParams()):
    """Mechanical energy (J) about the stance foot; ``-tau theta`` is the ankle torque's potential."""
    m, l, b, g = p.leg_mass, p.leg_length, p.leg_mass_distance, p.gravity
    g1 = g * ((p.hip_mass + m) * l + m * (l - b))
    return (kinetic_energy(theta, alpha, omega, alpha_rate, p) + g1 * np.cos(theta)
            - m * g * b * np.cos(np.asarray(theta) - alpha) - tau * theta)


def point_masses(theta, alpha, omega, alpha_rate, p: LegMassParams = LegMassParams()):
    """[(mass, position, velocity)] of the hip, stance-leg and swing-leg masses; x forward, z up, stance foot at 0."""
    l, b = p.leg_length, p.leg_mass_distance
    ts, os_ = theta - alpha, omega - alpha_rate

    def e(a):
        return np.array([math.sin(a), math.cos(a)])

    def de(a, rate):
        return rate * np.array([math.cos(a), -math.sin(a)])
    hip, v_hip = l * e(theta), l * de(theta, omega)
    return [(p.hip_mass, hip, v_hip), (p.leg_mass, (l - b) * e(theta), (l - b) * de(theta, omega)),
            (p.leg_mass, hip - b * e(ts), v_hip - b * de(ts, os_))]


def angular_momentum(masses, about) -> float:
    """Sum of m (r - about) x v over ``masses`` (kg m^2/s, + for a forward rotation: z x x)."""
    return float(sum(m * ((r[1] - about[1]) * v[0] - (r[0] - about[0]) * v[1]) for m, r, v in masses))


def impact(theta, alpha, omega, alpha_rate, p: LegMassParams = LegMassParams()):
    """Impact map at touchdown: (theta+, alpha+, omega+, alpha_rate+) on the new stance leg.

    The legs swap (theta+ = theta - alpha, alpha+ = -alpha).  Conserved: the
    angular momentum of the walker about the new foot, ``A v+ = B v-`` with
    ``v = (omega, omega_s)`` (first rows), and that of the trailing leg about
    the hip (second rows, divided by m)::

        A = [[(m_H + m) l^2 + m (l-b)^2 - m l b C,  m b^2 - m l b C],
             [-b l C,                              b^2          ]]
        B = [[(m_H l^2 + 2 m (l-b) l) C - m b (l-b),  -m b (l-b)],
             [-b (l-b),                               0        ]]

    With m = 0 the first row is the planar ``omega+ = omega- cos(alpha)``.
    """
    m, l, b = p.leg_mass, p.leg_length, p.leg_mass_distance
    C = np.cos(alpha)
    os_ = omega - alpha_rate
    r1 = ((p.hip_mass * l * l + 2.0 * m * (l - b) * l) * C - m * b * (l - b)) * omega - m * b * (l - b) * os_
    a11 = p.inertia - m * l * b * C
    # second row: omega_s+ = (l C omega+ - (l - b) omega-) / b
    om_p = (r1 + m * (b - l * C) * (l - b) * omega) / (a11 + m * (b - l * C) * l * C)
    os_p = (l * C * om_p - (l - b) * omega) / b
    return theta - alpha, -alpha, om_p, om_p - os_p


def push_velocity_change(theta, alpha, impulse, p: LegMassParams = LegMassParams()):
    """(delta omega, delta alpha_rate) in rad/s from a horizontal impulse ``impulse`` (N s, + forward) on the hip.

    The generalised impulse is ``(l cos(theta) J, 0)`` on (theta, theta_s) and
    ``M delta q' = Q``: ``delta omega = l cos(theta) J / (M11 - m l^2 C^2)``,
    ``delta omega_s = (l C / b) delta omega``.  With m = 0 this is the planar
    ``J cos(theta) / (m_H l)``.
    """
    m, l, b = p.leg_mass, p.leg_length, p.leg_mass_distance
    C = np.cos(alpha)
    d_om = l * np.cos(theta) * impulse / (p.inertia - m * l * l * C * C)
    return d_om, d_om * (1.0 - l * C / b)


# --- vectorised 1 ms RK4 -------------------------------------------------------

def _acc(th, al, om, ar, tau, phi, p):
    return stance_accel(np.sin(th), np.cos(th), np.sin(al), np.cos(al), al, om, ar, tau, phi, p)


def _rk4(th, al, om, ar, at, aa, tau, phi, h, p):
    """One RK4 step for arrays; (at, aa) is the acceleration at the start; returns the end state and acceleration."""
    hh = 0.5 * h
    om2, ar2 = om + hh * at, ar + hh * aa
    a2t, a2a = _acc(th + hh * om, al + hh * ar, om2, ar2, tau, phi, p)
    om3, ar3 = om + hh * a2t, ar + hh * a2a
    a3t, a3a = _acc(th + hh * om2, al + hh * ar2, om3, ar3, tau, phi, p)
    om4, ar4 = om + h * a3t, ar + h * a3a
    a4t, a4a = _acc(th + h * om3, al + h * ar3, om4, ar4, tau, phi, p)
    h6 = h / 6.0
    th1 = th + h6 * (om + 2.0 * (om2 + om3) + om4)
    al1 = al + h6 * (ar + 2.0 * (ar2 + ar3) + ar4)
    om1 = om + h6 * (at + 2.0 * (a2t + a3t) + a4t)
    ar1 = ar + h6 * (aa + 2.0 * (a2a + a3a) + a4a)
    a1t, a1a = _acc(th1, al1, om1, ar1, tau, phi, p)
    return th1, al1, om1, ar1, a1t, a1a


def _power(al, ar, phi, p):
    """|u alpha_rate| (W), the hip servo's mechanical power."""
    return np.abs(hip_torque(al, ar, phi, p) * ar)


def _phase(th, al, om, ar, tau, phi, t_left, phase: int, p: LegMassParams, dtype, pool: int = 100_000):
    """Integrate from (theta, alpha, omega, alpha_rate) to touchdown (phase 1) or to TOP (phase 2).

    Returns (reason (-1 = reached), time, theta, alpha, omega, alpha_rate,
    hip work) at the event, per input.  Phase 1 arms the touchdown guard once
    it is positive (scuffing ignored before) and ends at its next crossing of
    0; phase 2 ends where theta reaches 0.  Streaming: at most ``pool``
    trajectories are integrated at once and finished rows are replaced from
    the queue, so the arrays stay large (numpy's per-call cost stays small).
    """
    n = th.size
    reason = np.full(n, NO_TOP, dtype=np.int8)
    out = [np.full(n, np.nan) for _ in range(6)]
    h = dtype(p.dt)
    inputs = [np.asarray(x, dtype=dtype) for x in (th, al, om, ar, tau, phi)]
    t_left = np.asarray(t_left, dtype=float)
    q = 0
    S = None      # th, al, om, ar, at, aa, pw, work, tau, phi, armed, t_left, kstep, rows
    while True:
        n_act = 0 if S is None else S[-1].size
        if q < n and n_act < 0.75 * pool:
            add = np.arange(q, min(n, q + pool - n_act))
            q += add.size
            th0, al0, om0, ar0, tau0, phi0 = (x[add] for x in inputs)
            at0, aa0 = _acc(th0, al0, om0, ar0, tau0, phi0, p)
            fresh = [th0, al0, om0, ar0, at0, aa0, _power(al0, ar0, phi0, p), np.zeros(add.size, dtype),
                     tau0, phi0, touchdown_guard(th0, al0) > 0, t_left[add], np.zeros(add.size, np.int32), add]
            S = fresh if not n_act else [np.concatenate([x, y]) for x, y in zip(S, fresh)]
        if S is None or S[-1].size == 0:
            break
        th, al, om, ar, at, aa, pw, work, tau, phi, armed, tl, kstep, rows = S
        th1, al1, om1, ar1, at1, aa1 = _rk4(th, al, om, ar, at, aa, tau, phi, h, p)
        pw1 = _power(al1, ar1, phi, p)
        kstep += 1
        fail = np.zeros(rows.size, dtype=np.int8)
        if phase == 1:
            g0, g1 = touchdown_guard(th, al), touchdown_guard(th1, al1)
            hit = armed & (g1 <= 0) & (om >= 0)
            idx = np.nonzero(hit)[0]
            if idx.size:
                s = _hermite_cross(g0[idx], ar[idx] - 2 * om[idx], g1[idx], ar1[idx] - 2 * om1[idx], 0.0, h)
            armed |= g1 > 0
            fail[~hit & (om1 < 0)] = FELL_BACK
            fail[~hit & (fail == 0) & (th1 > p.max_touchdown_pitch)] = NO_TOUCHDOWN
        else:
            hit = th1 >= 0
            idx = np.nonzero(hit)[0]
            if idx.size:
                s = _hermite_cross(th[idx], om[idx], th1[idx], om1[idx], 0.0, h)
            fail[~hit & (om1 <= 0)] = NO_TOP
        fail[~hit & (kstep * p.dt > tl)] = NO_TOP
        if idx.size:
            r = rows[idx]
            sf = s.astype(float)
            out[0][r] = (kstep[idx] - 1 + sf) * p.dt
            out[1][r] = _hermite(th[idx], om[idx], th1[idx], om1[idx], s, h)
            out[2][r] = _hermite(al[idx], ar[idx], al1[idx], ar1[idx], s, h)
            out[3][r] = _hermite(om[idx], at[idx], om1[idx], at1[idx], s, h)
            out[4][r] = _hermite(ar[idx], aa[idx], ar1[idx], aa1[idx], s, h)
            pc = _power(out[2][r], out[4][r], phi[idx].astype(float), p)
            out[5][r] = work[idx] + 0.5 * sf * p.dt * (pw[idx] + pc)
            reason[r] = -1
        work += (0.5 * h) * (pw + pw1)
        S = [th1, al1, om1, ar1, at1, aa1, pw1, work, tau, phi, armed, tl, kstep, rows]
        done = hit | (fail != 0)
        if done.any():
            fr = np.nonzero(fail != 0)[0]
            reason[rows[fr]] = fail[fr]
            keep = np.nonzero(~done)[0]
            S = [x[keep] for x in S]
    return (reason, *out)


def _valid(w0, a0, r0, phi, tau, p: LegMassParams):
    return (np.isfinite(w0) & np.isfinite(a0) & np.isfinite(r0) & np.isfinite(phi) & np.isfinite(tau)
            & (w0 >= 0.0) & (w0 <= p.max_pitch_rate)
            & (np.abs(a0) <= p.max_swing_angle + 1e-12) & (np.abs(r0) <= p.max_swing_rate + 1e-12)
            & (phi > 0.0) & (phi < p.max_step_angle)
            & (np.abs(tau) <= p.max_ankle_torque + 1e-12))


def step_map(pitch_rate, swing_angle, swing_rate, step_angle, ankle_torque,
             p: LegMassParams = LegMassParams(), dtype=np.float64, chunk: int = 100_000) -> LegMassStepResult:
    """Vectorised TOP-to-TOP map of the compass gait with leg mass; arguments broadcast.

    Phase 1 from TOP (theta = 0) to touchdown, the impact, phase 2 to the next
    TOP, under the hip servo to ``step_angle`` and the constant ankle torque.
    ``dtype=np.float32`` integrates in single precision (the DP table builder
    uses it; a test bounds the difference).  Invalid inputs get INVALID.
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                 (pitch_rate, swing_angle, swing_rate, step_angle, ankle_torque)))
    shape = arrs[0].shape
    w0, a0, r0, phi, tau = (a.ravel() for a in arrs)
    n = w0.size
    out = [np.full(n, np.nan) for _ in range(6)]
    reason = np.full(n, INVALID, dtype=np.int8)
    iv = np.nonzero(_valid(w0, a0, r0, phi, tau, p))[0]
    for lo in range(0, iv.size, chunk):
        i = iv[lo:lo + chunk]
        zero = np.zeros(i.size)
        r1, t1, th, al, om, ar, w1 = _phase(zero, a0[i], w0[i], r0[i], tau[i], phi[i],
                                            np.full(i.size, p.max_step_time), 1, p, dtype)
        reason[i] = np.where(r1 == -1, OK, r1)
        ok = np.nonzero(r1 == -1)[0]
        th_p, al_p, om_p, ar_p = impact(th[ok], al[ok], om[ok], ar[ok], p)
        r2, t2, _, al2, om2, ar2, w2 = _phase(th_p, al_p, om_p, ar_p, tau[i][ok], phi[i][ok],
                                              p.max_step_time - t1[ok], 2, p, dtype)
        r2 = np.where((r2 == -1) & (om2 > p.max_pitch_rate), TOO_FAST, r2)
        reason[i[ok]] = np.where(r2 == -1, OK, r2)
        good = ok[r2 == -1]
        sub = r2 == -1
        length = p.leg_length * (np.sin(th[good]) - np.sin(th[good] - al[good]))   # the feet at touchdown
        for o, v in zip(out, (om2[sub], al2[sub], ar2[sub], t1[good] + t2[sub], w1[good] + w2[sub], length)):
            o[i[good]] = v
    return LegMassStepResult(*(o.reshape(shape) for o in out[:5]), reason.reshape(shape), out[5].reshape(shape))


# --- the 1 ms simulator's hooks -------------------------------------------------

class _SwingGuard:
    """The touchdown guard of one step: ``alpha - 2 theta`` once armed, +1 before (the swing foot scuffs).

    Armed at the first state it sees with the swing foot above the ground
    ahead of the stance foot (``alpha > 2 theta``); the core calls it on each
    tick's end state in order, so the arming happens on the same 1 ms states
    as in the vectorised step map.
    """

    __slots__ = ("armed",)

    def __init__(self, armed: bool):
        self.armed = armed

    def __call__(self, y):
        g = y[1] - 2.0 * y[0]
        if self.armed:
            return g
        if g > 0.0:
            self.armed = True
            return g
        return 1.0


def _guard_rate(y):
    return y[3] - 2.0 * y[2]


class LegMassHooks(SimulatorHooks):
    """The compass gait with leg mass in the 1 ms simulator core: x = alpha, the swing leg's hip angle.

    The hip servo's target is the step angle in force, which the core hands
    to :meth:`accel` with the ankle torque.
    """

    params_type = LegMassParams
    title = "the walker with leg mass"
    extra = ("alpha", "alpha_rate")
    top_name = "last_top_swing"
    reasons = REASONS

    def initial(self, swing_angle: float | None = None, swing_rate: float = 0.0):
        """The swing leg at hip angle ``swing_angle`` (rad, default ``standing_swing_angle``) and rate at TOP 0."""
        p = self.p
        swing_angle = p.standing_swing_angle if swing_angle is None else swing_angle
        return (within("initial swing angle", swing_angle, p.max_swing_angle, "rad"),
                within("initial swing rate", swing_rate, p.max_swing_rate, "rad/s"), None)

    def accel(self, tau, step_angle, action):
        p, sin, cos = self.p, math.sin, math.cos

        def acc(y):
            th, al, om, ar = y
            return stance_accel(sin(th), cos(th), sin(al), cos(al), al, om, ar, tau, step_angle, p)
        return acc

    def touchdown(self, sim) -> Touchdown:
        return Touchdown(0.5 * sim.step_angle, _SwingGuard(sim.alpha - 2.0 * sim.theta > 0.0), _guard_rate)

    def impact(self, sim, y, td):
        th, al = y[0], y[1]
        l = self.p.leg_length
        foot_x = sim.foot_x + l * (math.sin(th) - math.sin(th - al))
        th_p, al_p, om_p, ar_p = (float(v) for v in impact(th, al, y[2], y[3], self.p))
        return (th_p, al_p, om_p, ar_p), (foot_x, sim.foot_y, sim.foot_z)

    def fell(self, phase, y):
        return REASONS[NO_TOUCHDOWN] if phase == 1 and y[0] > self.p.max_touchdown_pitch else ""

    def push(self, y, impulse, lateral):
        d_om, d_ar = (float(v) for v in push_velocity_change(y[0], y[1], impulse, self.p))
        return (y[0], y[1], y[2] + d_om, y[3] + d_ar), d_om, 0.0

    def hip_torque(self, sim):
        return float(hip_torque(sim.alpha, sim.alpha_rate, sim.step_angle, self.p))

    def hip_state(self, sim) -> HipState:
        l = self.p.leg_length
        th, al, om, ar = sim.y
        s, c = math.sin(th), math.cos(th)
        return HipState(th, om, al, ar, sim.foot_x + l * s, sim.foot_z + l * c, l * c * om, -l * s * om,
                        sim.foot_x, sim.foot_z, hip_pitch_effort=self.hip_torque(sim))


HOOKS = LegMassHooks
