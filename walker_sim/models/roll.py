"""3D compass-gait walker with roll (paper Section IV).

A 3D inverted pendulum: a point mass ``m`` at the hip on massless straight
legs of length ``l`` (m = l = 1, I = m l^2 = 1 about the ankle, g = 9.81,
1 ms RK4).  The stance leg's orientation is a universal joint at the ankle,
pitch first (inner gimbal) and roll second (outer gimbal); the swing leg hangs
from the hip on the same arrangement.  Yaw has no effect on a point mass and
is ignored.  All physics of this walker lives here and is used by both the
1 ms simulator (:class:`walker_sim.simulator.RollSimulator`, through
:class:`RollHooks`) and the DP (the roll problem).

Frame: x forward, z up, and lateral positions are reported as ``y`` = + to the
right (so that + roll and + lateral placement both mean "to the right", the
paper's sign; the rotation sense of roll is REP 103's, a right-hand rotation
about the forward axis).  The stance leg (foot to hip) points along
``u = R_x(roll) R_y(pitch) z = (sin th, -cos th sin ph, cos th cos ph)`` in
(forward, left, up), i.e. the hip is ``l cos(th) sin(ph)`` to the right of the
stance foot.

=====  ================  ======  ===============  =========================================
index  name              unit    range            sign convention
=====  ================  ======  ===============  =========================================
q[0]   ``theta``         rad     (-pi/2, pi/2)    stance pitch, + = hip ahead of the foot
q[1]   ``phi``           rad     (-1, 1)          stance roll, + = hip right of the foot
q'[0]  ``omega``         rad/s   any              d theta / dt
q'[1]  ``rho``           rad/s   any              d phi / dt
TOP    ``pitch_rate``    rad/s   [0, 3]           omega when theta = 0 (Poincare state)
TOP    ``roll``          rad     [-0.25, 0.25]    phi at TOP (Poincare state)
TOP    ``roll_rate``     rad/s   [-0.5, 0.5]      rho at TOP (Poincare state)
u[0]   ``step_angle``    rad     (0, 1)           swing pitch hip angle at touchdown (the
                                                  paper's phi), + = swing foot ahead
u[1]   ``step_roll``     rad     [-0.5, 0.5]      swing roll hip angle at touchdown (the
                                                  paper's phi_roll), + = swing foot placed
                                                  to the right of the hip
u[2]   ``ankle_torque``  N m     [-1, 1]          stance ankle, pitch only, + forward
=====  ================  ======  ===============  =========================================

Hybrid dynamics (derivation in ``docs/roll_model.md``):

* kinetic and potential energy ``T = 1/2 I (omega^2 + cos^2(theta) rho^2)``,
  ``V = m g l cos(theta) cos(phi)``; the ankle torque is the generalised force
  on theta;
* stance dynamics (Lagrange)::

      theta'' = (m g l sin(theta) cos(phi) + tau) / I - sin(theta) cos(theta) rho^2
      phi''   = (m g l / I) sin(phi) / cos(theta) + 2 tan(theta) omega rho

* touchdown guard: the swing foot reaches the ground,
  ``G = cos(phi) [A cos(theta) - B sin(theta)] - C sin(phi) = 0`` with
  ``A = 1 - cos(s) cos(r)``, ``B = sin(s)``, ``C = cos(s) sin(r)`` for step angle
  ``s`` and step roll ``r`` (``l G`` is the swing foot's height); at zero roll it
  is the planar ``theta = s / 2``.  On uneven ground the foot lands on the
  next foothold ``dh`` above the stance foot: ``G = dh / l`` (the simulator's
  :class:`RollHooks`; the vectorised step map is flat ground);
* impact map: the point mass hits the massless new leg; the velocity component
  along the new leg is lost, so angular momentum about the new foot is
  conserved; the new stance angles are those of the swing leg,
  ``u+ = R_x(phi) R_y(theta) R_x(-r) R_y(-s) z``;
* energy ``E = T + V - tau theta`` (conserved along a stance phase).

At zero roll, zero roll rate and zero step roll the model is exactly the
planar walker of :mod:`walker_sim.models.planar`, and it is mirror-symmetric:
the step map commutes with ``(roll, roll_rate, step_roll) -> -(...)``.

The TOP-to-TOP step map integrates the stance dynamics with the simulator's
1 ms RK4, vectorised over trajectories.  The phase before touchdown does not
depend on the hip angles (massless legs), so :func:`step_groups` integrates it
once per (state, ankle torque), records it at stance-pitch levels 10 mrad
apart, and reads every (step angle, step roll) touchdown off that one
trajectory (cubic Hermite in theta between levels, Newton on ``G``).  The
phase after touchdown depends on both hip angles and is integrated per pair.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import planar
from .hermite import _hermite, _hermite_cross
from .hooks import HipState, SimulatorHooks, Touchdown, height_change, within
from .planar import FELL_BACK, INVALID, NO_TOP, OK, TOO_FAST  # noqa: F401  (re-exported)
from .planar import PlanarParams, StepResult
from .planar import forward_speed  # noqa: F401  (2 l sin(phi/2) / T, the cost's estimate)

FELL_SIDEWAYS = 5  # |roll| >= params.fall_roll at touchdown or at TOP, or >= RUNAWAY_ROLL at any
#                    time: the hip fell sideways (checked at the events, so that the step map and
#                    the simulator agree whatever the phase of the 1 ms grid)
NO_TOUCHDOWN = 6   # the swing foot is below the ground at TOP (it would scuff), or does not
#                    reach the ground before the stance pitch passes params.max_touchdown_pitch
LANDED_PAST_TOP = 7  # the new stance leg is at or past vertical right after the impact (a large step
#                    roll lands the swing foot only after the hip has passed over it): no TOP on that leg
# On uneven ground (walker_sim.perturbations.Terrain), with the next foothold dh != 0 above the stance foot:
TRIPPED = 8          # the next foothold is above the swing foot at TOP (on flat ground: no_touchdown)
MISSED_FOOTHOLD = 9  # a lower foothold is not reached before params.max_touchdown_pitch (flat: no_touchdown)
REASONS = (planar.REASONS + ("fell_sideways", "no_touchdown", "landed_past_top")
           + planar.TERRAIN_REASONS[len(planar.REASONS):])
RUNAWAY_ROLL = 0.5 * math.pi - 0.05  # rad: the hip is nearly on the ground sideways

# Wall time spent in each phase of the step map since the last reset_profile().
PROFILE = {"phase1_s": 0.0, "readoff_s": 0.0, "phase2_s": 0.0, "groups": 0, "phase2_trajectories": 0}


def reset_profile() -> None:
    PROFILE.update(phase1_s=0.0, readoff_s=0.0, phase2_s=0.0, groups=0, phase2_trajectories=0)


@dataclass(frozen=True)
class RollParams:
    """Physical parameters and ranges of the walker with roll (paper Section IV)."""

    mass: float = 1.0                 # kg, point mass at the hip
    leg_length: float = 1.0           # m, massless legs
    gravity: float = 9.81             # m/s^2
    dt: float = 0.001                 # s, integration step
    max_pitch_rate: float = 3.0       # rad/s, TOP pitch-rate range [0, 3] (foot lift-off above)
    max_roll: float = 0.25            # rad, |roll| range of the TOP state
    max_roll_rate: float = 0.5        # rad/s, |roll rate| range of the TOP state
    max_step_angle: float = 1.0       # rad, exclusive bound of the step angle (friction cone)
    max_step_roll: float = 0.5        # rad, |step roll| bound (avoid slipping on landing)
    max_ankle_torque: float = 1.0     # N m, |tau| bound (centre of pressure in a 20 cm foot)
    max_step_time: float = 4.0        # s, a step that has not reached TOP by then is NO_TOP
    fall_roll: float = 1.0            # rad, |roll| at which the hip has fallen sideways
    max_touchdown_pitch: float = 0.75  # rad, stance pitch by which the swing foot must land

    inertia = PlanarParams.inertia   # kg m^2, I = m l^2 about the ankle

    @property
    def alpha(self) -> float:
        """No-effort roll direction: roll rate = -alpha roll near upright, alpha = sqrt(m g l / I) (1/s).

        The paper prints alpha = m g l / I; the linearised roll dynamics
        ``phi'' = (m g l / I) phi`` have eigenvalues +-sqrt(m g l / I), and the
        stable one gives the no-effort direction (see ``docs/roll_model.md``).
        """
        return math.sqrt(self.mass * self.gravity * self.leg_length / self.inertia)

    to_dict = PlanarParams.to_dict


class RollStepResult(NamedTuple):
    """Outcome of one TOP-to-TOP step (arrays shaped like the broadcast inputs)."""

    next_pitch_rate: np.ndarray  # rad/s at the next TOP (nan where failed)
    next_roll: np.ndarray        # rad at the next TOP (nan where failed)
    next_roll_rate: np.ndarray   # rad/s at the next TOP (nan where failed)
    step_time: np.ndarray        # s from TOP to TOP (nan where failed)
    reason: np.ndarray           # int8 failure reason, OK = 0

    fell = StepResult.fell


# --- hybrid dynamics pieces ----------------------------------------------------

def stance_acceleration(theta, phi, omega, rho, tau, p: RollParams = RollParams()):
    """(theta'', phi'') of the stance dynamics (rad/s^2)."""
    return stance_accel(np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi), omega, rho, tau, p)


def stance_accel(st, ct, sp, cp, om, rh, tau, p: RollParams):
    """(theta'', phi'') from the sines and cosines of theta and phi (scalars or arrays).

    The integrators' form of the stance dynamics: the 1 ms simulator and the
    vectorised step map both call it.
    """
    k = p.mass * p.gravity * p.leg_length / p.inertia
    a_th = k * st * cp + tau * (1.0 / p.inertia) - st * ct * (rh * rh)
    a_ph = k * sp / ct + 2.0 * (st / ct) * (om * rh)
    return a_th, a_ph


_accel = stance_accel   # the former private name, still used by the roll problem's alpha check


def guard_coefficients(step_angle, step_roll):
    """(A, B, C) of the touchdown guard for hip angles (step_angle, step_roll)."""
    cs, ss = np.cos(step_angle), np.sin(step_angle)
    cr, sr = np.cos(step_roll), np.sin(step_roll)
    return 1.0 - cs * cr, ss, cs * sr


def touchdown_guard(theta, phi, step_angle, step_roll):
    """Swing-foot height over l: positive while the foot is in the air, zero at touchdown."""
    A, B, C = guard_coefficients(step_angle, step_roll)
    return np.cos(phi) * (A * np.cos(theta) - B * np.sin(theta)) - C * np.sin(phi)


def leg_vector(theta, phi):
    """Unit vector from the stance foot to the hip in (forward, right, up)."""
    ct = np.cos(theta)
    return np.stack(np.broadcast_arrays(np.sin(theta), ct * np.sin(phi), ct * np.cos(phi)), axis=-1)


def hip_velocity(theta, phi, omega, rho, p: RollParams = RollParams()):
    """Hip velocity (forward, right, up) in m/s relative to the stance foot."""
    l = p.leg_length
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    return np.stack(np.broadcast_arrays(l * ct * omega, l * (cp * ct * rho - st * sp * omega),
                                        -l * (st * cp * omega + ct * sp * rho)), axis=-1)


def push_velocity_change(theta, phi, impulse_x, impulse_y=0.0, p: RollParams = RollParams()):
    """(delta omega, delta rho) in rad/s from a horizontal impulse on the hip (N s; x forward, y right).

    The ground takes the impulse's component along the rigid massless leg,
    so the hip velocity changes by the rest, ``(J - (J.e) e) / m``.  The two
    columns of :func:`hip_velocity`'s map, ``l (cos t, -sin t sin f, -sin t cos f)``
    for omega and ``l cos t (0, cos f, -sin f)`` for rho, are orthogonal with
    norms ``l`` and ``l cos t``, which gives
    ``delta omega = (Jx cos t - Jy sin t sin f) / (m l)`` and
    ``delta rho = Jy cos f / (m l cos t)``.  Upright, 1 N s is 1 rad/s of
    pitch or roll rate for the paper's walker.
    """
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    ml = p.mass * p.leg_length
    return (impulse_x * ct - impulse_y * st * sp) / ml, impulse_y * cp / (ml * ct)


def swing_leg_angles(theta, phi, step_angle, step_roll):
    """World (pitch, roll) of the swing leg for hip angles (step_angle, step_roll).

    ``u_sw = R_x(phi) R_y(theta) R_x(-step_roll) R_y(-step_angle) z`` in (forward,
    left, up); returned in the stance-angle convention, so they are the new
    stance angles at touchdown.
    """
    cs, ss = np.cos(step_angle), np.sin(step_angle)
    cr, sr = np.cos(step_roll), np.sin(step_roll)
    x0, y0, z0 = -ss, cs * sr, cs * cr                       # R_x(-r) R_y(-s) z, (fwd, left, up)
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    x1, z1 = x0 * ct + z0 * st, -x0 * st + z0 * ct           # R_y(theta)
    y2, z2 = y0 * cp - z1 * sp, y0 * sp + z1 * cp            # R_x(phi)
    return np.arcsin(np.clip(x1, -1.0, 1.0)), np.arctan2(-y2, z2)


def impact(theta, phi, omega, rho, step_angle, step_roll, p: RollParams = RollParams()):
    """Impact map at touchdown: (theta+, phi+, omega+, rho+) on the new stance leg.

    The hip velocity keeps its components perpendicular to the new leg (the
    one along it is absorbed), which conserves the angular momentum of the
    point mass about the new foot.
    """
    th_p, ph_p = swing_leg_angles(theta, phi, step_angle, step_roll)
    st, ct, sp, cp = np.sin(theta), np.cos(theta), np.sin(phi), np.cos(phi)
    # v/l = omega e_theta + cos(theta) rho e_phi, in (fwd, right, up):
    # e_theta = (ct, -st sp, -st cp), e_phi = (0, cp, -sp)
    vx = ct * omega
    vy = -st * sp * omega + ct * rho * cp
    vz = -st * cp * omega - ct * rho * sp
    st2, ct2, sp2, cp2 = np.sin(th_p), np.cos(th_p), np.sin(ph_p), np.cos(ph_p)
    om_p = vx * ct2 - vy * st2 * sp2 - vz * st2 * cp2
    rh_p = (vy * cp2 - vz * sp2) / ct2
    return th_p, ph_p, om_p, rh_p


def kinetic_energy(theta, omega, rho, p: RollParams = RollParams()):
    return 0.5 * p.inertia * (omega ** 2 + (np.cos(theta) * rho) ** 2)


def energy(theta, phi, omega, rho, tau=0.0, p: RollParams = RollParams()):
    """Mechanical energy (J) about the stance foot; ``-tau theta`` is the ankle torque's potential."""
    return (kinetic_energy(theta, omega, rho, p)
            + p.mass * p.gravity * p.leg_length * np.cos(theta) * np.cos(phi) - tau * theta)


def angular_momentum_about(foot, hip, velocity, p: RollParams = RollParams()):
    """m (hip - foot) x v, kg m^2/s (any consistent frame)."""
    return p.mass * np.cross(np.asarray(hip) - np.asarray(foot), velocity)


def swing_hip_roll(theta, step_angle, step_roll):
    """Display swing roll hip angle: ramps with the mirror swing, step_roll at touchdown, 0 at TOP."""
    return step_roll * np.clip(2.0 * theta / step_angle, -1.0, 1.0)


# --- vectorised 1 ms RK4 -------------------------------------------------------

def _rk4(th, ph, om, rh, ath, aph, tau, h, p):
    """One RK4 step for arrays; (ath, aph) is the acceleration at the start."""
    hh = 0.5 * h
    om2, rh2 = om + hh * ath, rh + hh * aph
    t2, p2 = th + hh * om, ph + hh * rh
    a2t, a2p = stance_accel(np.sin(t2), np.cos(t2), np.sin(p2), np.cos(p2), om2, rh2, tau, p)
    om3, rh3 = om + hh * a2t, rh + hh * a2p
    t3, p3 = th + hh * om2, ph + hh * rh2
    a3t, a3p = stance_accel(np.sin(t3), np.cos(t3), np.sin(p3), np.cos(p3), om3, rh3, tau, p)
    om4, rh4 = om + h * a3t, rh + h * a3p
    t4, p4 = th + h * om3, ph + h * rh3
    a4t, a4p = stance_accel(np.sin(t4), np.cos(t4), np.sin(p4), np.cos(p4), om4, rh4, tau, p)
    h6 = h / 6.0
    th1 = th + h6 * (om + 2.0 * (om2 + om3) + om4)
    ph1 = ph + h6 * (rh + 2.0 * (rh2 + rh3) + rh4)
    om1 = om + h6 * (ath + 2.0 * (a2t + a3t) + a4t)
    rh1 = rh + h6 * (aph + 2.0 * (a2p + a3p) + a4p)
    a1t, a1p = stance_accel(np.sin(th1), np.cos(th1), np.sin(ph1), np.cos(ph1), om1, rh1, tau, p)
    return th1, ph1, om1, rh1, a1t, a1p


def _hermite_d(x0, v0, x1, v1, s, h):
    """d/dx of the cubic Hermite (per unit of the step variable)."""
    s2 = s * s
    return ((6 * s2 - 6 * s) * x0 + (3 * s2 - 4 * s + 1) * h * v0
            + (-6 * s2 + 6 * s) * x1 + (3 * s2 - 2 * s) * h * v1) / h


LEVEL_STEP = 0.01  # rad between recorded stance-pitch levels of phase 1 (Hermite error ~1e-10)


def _phase1_levels(w0, ph0, rh0, tau, p: RollParams, dtype, theta_max):
    """Integrate from TOP, recording (t, omega, phi, rho) at theta = 0, d, 2d, ... <= theta_max.

    Returns (levels (J,), rec (G, J, 4) nan where not reached, stop reason (G,)).
    The stop reason is OK when every level was reached, else why it stopped.
    """
    levels = np.arange(0.0, theta_max + 1e-12, LEVEL_STEP)
    J = levels.size
    G = w0.size
    rec = np.full((G, J, 4), np.nan)
    rec[:, 0, 0], rec[:, 0, 1], rec[:, 0, 2], rec[:, 0, 3] = 0.0, w0, ph0, rh0
    stop = np.full(G, OK, dtype=np.int8)
    h = dtype(p.dt)
    th = np.zeros(G, dtype)
    ph, om, rh, tq = (a.astype(dtype) for a in (ph0, w0, rh0, tau))
    ath, aph = stance_accel(np.sin(th), np.cos(th), np.sin(ph), np.cos(ph), om, rh, tq, p)
    rows = np.arange(G)
    stuck = (om == 0) & (ath <= 0)
    stop[stuck] = FELL_BACK
    keep = ~stuck
    rows, th, ph, om, rh, ath, aph, tq = (a[keep] for a in (rows, th, ph, om, rh, ath, aph, tq))
    ptr = np.ones(rows.size, dtype=np.int64)
    lv = levels.astype(dtype)
    n_steps = int(np.ceil(p.max_step_time / p.dt))
    for n in range(n_steps):
        if rows.size == 0:
            break
        th1, ph1, om1, rh1, at1, ap1 = _rk4(th, ph, om, rh, ath, aph, tq, h, p)
        pending = np.ones(rows.size, dtype=bool)
        while True:
            cand = np.nonzero(pending & (ptr < J))[0]
            if cand.size == 0:
                break
            tg = lv[ptr[cand]]
            hit = th1[cand] >= tg
            cand, tg = cand[hit], tg[hit]
            pending[:] = False
            if cand.size == 0:
                break
            s = _hermite_cross(th[cand], om[cand], th1[cand], om1[cand], tg, h)
            r, k = rows[cand], ptr[cand]
            rec[r, k, 0] = (n + s.astype(float)) * p.dt
            rec[r, k, 1] = _hermite(om[cand], ath[cand], om1[cand], at1[cand], s, h)
            rec[r, k, 2] = _hermite(ph[cand], rh[cand], ph1[cand], rh1[cand], s, h)
            rec[r, k, 3] = _hermite(rh[cand], aph[cand], rh1[cand], ap1[cand], s, h)
            ptr[cand] += 1
            pending[cand] = True
        fail = np.zeros(rows.size, dtype=np.int8)
        fail[(om1 <= 0) | (th1 < 0)] = FELL_BACK
        fail[np.abs(ph1) >= RUNAWAY_ROLL] = FELL_SIDEWAYS
        done = (ptr >= J) | (fail != 0)
        if done.any():
            stop[rows[fail != 0]] = fail[fail != 0]
            keep = ~done
            rows, th, ph, om, rh, at1, ap1, tq, ptr = (a[keep] for a in (rows, th1, ph1, om1, rh1, at1, ap1,
                                                                        tq, ptr))
            th1, ph1, om1, rh1 = th, ph, om, rh
        ath, aph = at1, ap1
        th, ph, om, rh = th1, ph1, om1, rh1
    else:
        stop[rows] = NO_TOP
    return levels, rec, stop


def _readoff(levels, rec, stop, tau, s_ax, r_ax, p: RollParams, budget: int = 12_000_000):
    """Touchdown of every (group, step angle, step roll) on the recorded phase-1 trajectories.

    Returns per (G, F, R): reason (-1 where touchdown found), t, theta-, phi-, omega-, rho-.
    """
    G, J, _ = rec.shape
    per_group = np.ndim(s_ax) == 2
    F, R = s_ax.shape[-1], r_ax.shape[-1]
    if per_group:                                                       # (G, F, R): each group's own pairs
        A, B, C = guard_coefficients(s_ax[:, :, None], r_ax[:, None, :])
        shape = (G, F, R)
    else:                                                               # (1, F, R): shared by every group
        A, B, C = guard_coefficients(s_ax[None, :, None], r_ax[None, None, :])
        shape = (1, F, R)
    A, B, C = (np.broadcast_to(x, shape).reshape(shape[0], F * R) for x in (A, B, C))
    cl, sl = np.cos(levels), np.sin(levels)

    def lin_of(rows):   # (n, FR, J), float32
        return (A[rows, :, None] * cl - B[rows, :, None] * sl).astype(np.float32)

    lin = None if per_group else lin_of(slice(None))
    C32 = C.astype(np.float32)
    out_reason = np.empty((G, F * R), dtype=np.int8)
    out = [np.full((G, F * R), np.nan) for _ in range(5)]
    d = LEVEL_STEP
    chunk = max(1, budget // (F * R * J))
    for lo in range(0, G, chunk):
        hi = min(G, lo + chunk)
        ph = rec[lo:hi, :, 2]
        cph, sph = np.cos(ph).astype(np.float32), np.sin(ph).astype(np.float32)   # (g, J), nan beyond reach
        # the sign of the guard on the levels in float32 (only brackets the crossing; the
        # crossing itself is solved in float64 below, and a sign flip within float32
        # rounding of zero moves the bracket by one level, where Newton still converges)
        rows = slice(lo, hi) if per_group else slice(None)
        g = cph[:, None, :] * (lin_of(rows) if per_group else lin)
        g -= C32[rows, :, None] * sph[:, None, :]                       # (g, FR, J)
        below = g <= 0.0                                                # nan compares False
        first = np.argmax(below, axis=2)                                # (g, FR)
        found = np.take_along_axis(below, first[..., None], axis=2)[..., 0]
        gg = hi - lo
        reason = np.where(found, -1, np.broadcast_to(stop[lo:hi, None], (gg, F * R))).astype(np.int8)
        reached_all = stop[lo:hi, None] == OK
        reason = np.where(~found & reached_all, NO_TOUCHDOWN, reason)
        reason = np.where(found & (first == 0), NO_TOUCHDOWN, reason)   # below the ground at TOP
        ok = reason == -1
        out_reason[lo:hi] = reason
        gi, ai = np.nonzero(ok)
        if gi.size == 0:
            continue
        j = first[gi, ai]
        grow = gi + lo
        r0, r1 = rec[grow, j - 1], rec[grow, j]                          # (n, 4): t, omega, phi, rho
        th0 = levels[j - 1]
        tq = tau[grow]
        # slopes d/dtheta from the stance dynamics at both ends
        a0 = stance_accel(np.sin(th0), np.cos(th0), np.sin(r0[:, 2]), np.cos(r0[:, 2]), r0[:, 1], r0[:, 3], tq, p)
        th1 = levels[j]
        a1 = stance_accel(np.sin(th1), np.cos(th1), np.sin(r1[:, 2]), np.cos(r1[:, 2]), r1[:, 1], r1[:, 3], tq, p)
        # d/dtheta = (d/dt) / omega; omega = 0 only at level 0 of a start from standing, where
        # the zero slope is a (rare: touchdown within one level of TOP) approximation
        inv0 = np.where(r0[:, 1] > 0, 1.0 / np.where(r0[:, 1] > 0, r0[:, 1], 1.0), 0.0)
        inv1 = 1.0 / r1[:, 1]
        dph0, dph1 = r0[:, 3] * inv0, r1[:, 3] * inv1
        arow = grow if per_group else 0
        Aa, Bb, Cc = A[arow, ai], B[arow, ai], C[arow, ai]
        g0 = np.cos(r0[:, 2]) * (Aa * np.cos(th0) - Bb * np.sin(th0)) - Cc * np.sin(r0[:, 2])
        g1 = np.cos(r1[:, 2]) * (Aa * np.cos(th1) - Bb * np.sin(th1)) - Cc * np.sin(r1[:, 2])
        s = np.clip(g0 / np.where(g0 != g1, g0 - g1, 1.0), 0.0, 1.0)
        for _ in range(5):
            thx = th0 + s * d
            phx = _hermite(r0[:, 2], dph0, r1[:, 2], dph1, s, d)
            dphx = _hermite_d(r0[:, 2], dph0, r1[:, 2], dph1, s, d)
            cpx, spx = np.cos(phx), np.sin(phx)
            lx = Aa * np.cos(thx) - Bb * np.sin(thx)
            gx = cpx * lx - Cc * spx
            dg = (-spx * dphx * lx + cpx * (-Aa * np.sin(thx) - Bb * np.cos(thx)) - Cc * cpx * dphx) * d
            s = np.clip(s - gx / np.where(dg != 0, dg, 1.0), 0.0, 1.0)
        thx = th0 + s * d
        out[0][grow, ai] = _hermite(r0[:, 0], inv0, r1[:, 0], inv1, s, d)
        out[1][grow, ai] = thx
        out[2][grow, ai] = _hermite(r0[:, 2], dph0, r1[:, 2], dph1, s, d)
        out[3][grow, ai] = _hermite(r0[:, 1], a0[0] * inv0, r1[:, 1], a1[0] * inv1, s, d)
        out[4][grow, ai] = _hermite(r0[:, 3], a0[1] * inv0, r1[:, 3], a1[1] * inv1, s, d)
        side = np.abs(out[2][grow, ai]) >= p.fall_roll
        out_reason[grow[side], ai[side]] = FELL_SIDEWAYS
    shp = (G, F, R)
    return (out_reason.reshape(shp),) + tuple(o.reshape(shp) for o in out)


def _phase2(th, ph, om, rh, tau, t_left, p: RollParams, dtype, pool: int = 200_000):
    """Integrate from touchdown (theta < 0) to the next TOP (theta = 0), streaming a pool.

    Returns (reason, t, omega, phi, rho) at TOP per input.  An input already at
    or past vertical (theta >= 0) has no TOP on this leg: LANDED_PAST_TOP.
    """
    n = th.size
    reason = np.where(th >= 0, LANDED_PAST_TOP, NO_TOP).astype(np.int8)
    t_top, om_t, ph_t, rh_t = (np.full(n, np.nan) for _ in range(4))
    h = dtype(p.dt)
    queue = np.nonzero((om > 0) & (th < 0))[0]
    q = 0
    rows = np.empty(0, dtype=np.int64)
    kstep = np.empty(0, dtype=np.int32)
    S = None
    while True:
        if q < queue.size and rows.size < 0.75 * pool:
            add = queue[q:q + pool - rows.size]
            q += add.size
            t0, p0, o0, r0, q0 = (a[add].astype(dtype) for a in (th, ph, om, rh, tau))
            a0t, a0p = stance_accel(np.sin(t0), np.cos(t0), np.sin(p0), np.cos(p0), o0, r0, q0, p)
            fresh = [t0, p0, o0, r0, a0t, a0p, q0]
            S = fresh if S is None or rows.size == 0 else [np.concatenate([a, b]) for a, b in zip(S, fresh)]
            rows = np.concatenate([rows, add])
            kstep = np.concatenate([kstep, np.zeros(add.size, dtype=np.int32)])
        if rows.size == 0:
            break
        t0, p0, o0, r0, a0t, a0p, q0 = S
        t1, p1, o1, r1, a1t, a1p = _rk4(t0, p0, o0, r0, a0t, a0p, q0, h, p)
        kstep += 1
        top = t1 >= 0
        fail = np.zeros(rows.size, dtype=np.int8)
        fail[(o1 <= 0) & ~top] = NO_TOP
        fail[(np.abs(p1) >= RUNAWAY_ROLL) & ~top] = FELL_SIDEWAYS
        fail[kstep * p.dt > t_left[rows]] = NO_TOP
        idx = np.nonzero(top & (fail == 0))[0]
        if idx.size:
            s = _hermite_cross(t0[idx], o0[idx], t1[idx], o1[idx], 0.0, h)
            r = rows[idx]
            t_top[r] = (kstep[idx] - 1 + s.astype(float)) * p.dt
            om_t[r] = _hermite(o0[idx], a0t[idx], o1[idx], a1t[idx], s, h)
            ph_t[r] = _hermite(p0[idx], r0[idx], p1[idx], r1[idx], s, h)
            rh_t[r] = _hermite(r0[idx], a0p[idx], r1[idx], a1p[idx], s, h)
            reason[r] = np.where(om_t[r] > p.max_pitch_rate, TOO_FAST,
                                 np.where(np.abs(ph_t[r]) >= p.fall_roll, FELL_SIDEWAYS, OK))
        fr = np.nonzero(fail != 0)[0]
        reason[rows[fr]] = fail[fr]
        done = top | (fail != 0)
        S = [t1, p1, o1, r1, a1t, a1p, q0]
        if done.any():
            keep = np.nonzero(~done)[0]
            S = [a[keep] for a in S]
            rows, kstep = rows[keep], kstep[keep]
    return reason, t_top, om_t, ph_t, rh_t


def step_groups(w0, roll0, rate0, tau, step_angles, step_rolls, p: RollParams = RollParams(),
                dtype=np.float64, chunk: int = 200_000, group_chunk: int = 20_000) -> RollStepResult:
    """Step map for groups (state, torque) sharing one phase 1, for every (step angle, step roll).

    ``w0, roll0, rate0, tau`` have shape (G,); ``step_angles`` (F,) and
    ``step_rolls`` (R,) are the hip-angle axes shared by every group, or
    (G, F) and (G, R): each group's own.  Inputs must be valid (see
    :func:`step_map`).  Returns a RollStepResult of arrays shaped (G, F, R).
    """
    w0 = np.asarray(w0, dtype=float).ravel()
    G = w0.size
    roll0, rate0, tau = (np.broadcast_to(np.asarray(a, dtype=float), (G,)).copy() for a in (roll0, rate0, tau))
    s_ax = np.asarray(step_angles, dtype=float)
    r_ax = np.asarray(step_rolls, dtype=float)
    per_group = s_ax.ndim == 2
    if not per_group:
        s_ax, r_ax = s_ax.ravel(), r_ax.ravel()
    elif s_ax.shape[0] != G or r_ax.ndim != 2 or r_ax.shape[0] != G:
        raise ValueError(f"per-group axes must be (G, F) and (G, R) with G = {G}")
    F, R = s_ax.shape[-1], r_ax.shape[-1]
    out = [np.full((G, F, R), np.nan) for _ in range(4)]
    reason = np.empty((G, F, R), dtype=np.int8)
    for lo in range(0, G, group_chunk):
        hi = min(G, lo + group_chunk)
        t0 = time.perf_counter()
        levels, rec, stop = _phase1_levels(w0[lo:hi], roll0[lo:hi], rate0[lo:hi], tau[lo:hi], p, dtype,
                                           p.max_touchdown_pitch)
        t1 = time.perf_counter()
        sa, ra = (s_ax[lo:hi], r_ax[lo:hi]) if per_group else (s_ax, r_ax)
        rr, tc, thm, phm, omm, rhm = _readoff(levels, rec, stop, tau[lo:hi], sa, ra, p)
        t2 = time.perf_counter()
        ok = np.nonzero(rr.ravel() == -1)[0]
        gi = ok // (F * R)
        fi = (ok // R) % F
        ri = ok % R
        th_p, ph_p, om_p, rh_p = impact(thm.ravel()[ok], phm.ravel()[ok], omm.ravel()[ok], rhm.ravel()[ok],
                                        sa[gi, fi] if per_group else sa[fi], ra[gi, ri] if per_group else ra[ri], p)
        r2, t2b, w1, ph1, rh1 = _phase2(th_p, ph_p, om_p, rh_p, tau[lo:hi][gi],
                                        p.max_step_time - tc.ravel()[ok], p, dtype, pool=chunk)
        reason[lo:hi] = rr
        reason[lo:hi].reshape(-1)[ok] = r2          # views: the arrays are C-contiguous
        sub = r2 == OK
        good = ok[sub]
        for o, v in zip(out, (w1[sub], ph1[sub], rh1[sub], tc.ravel()[good] + t2b[sub])):
            o[lo:hi].reshape(-1)[good] = v
        t3 = time.perf_counter()
        PROFILE["phase1_s"] += t1 - t0
        PROFILE["readoff_s"] += t2 - t1
        PROFILE["phase2_s"] += t3 - t2
        PROFILE["groups"] += hi - lo
        PROFILE["phase2_trajectories"] += int(ok.size)
    return RollStepResult(*out, reason)


def _valid(w0, ph0, rh0, s, r, tau, p: RollParams):
    return (np.isfinite(w0) & np.isfinite(ph0) & np.isfinite(rh0) & np.isfinite(s) & np.isfinite(r)
            & np.isfinite(tau)
            & (w0 >= 0.0) & (w0 <= p.max_pitch_rate)
            & (np.abs(ph0) <= p.max_roll + 1e-12) & (np.abs(rh0) <= p.max_roll_rate + 1e-12)
            & (s > 0.0) & (s < p.max_step_angle)
            & (np.abs(r) <= p.max_step_roll + 1e-12)
            & (np.abs(tau) <= p.max_ankle_torque + 1e-12))


def step_map(pitch_rate, roll, roll_rate, step_angle, step_roll, ankle_torque,
             params: RollParams = RollParams(), dtype=np.float64, chunk: int = 200_000) -> RollStepResult:
    """Vectorised TOP-to-TOP map of the walker with roll; arguments broadcast.

    Inputs sharing (pitch rate, roll, roll rate, torque) share one phase-1
    integration that reads off each of their (step angle, step roll) pairs.
    Invalid inputs (outside the ranges of :class:`RollParams`) get INVALID.
    """
    p = params
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                 (pitch_rate, roll, roll_rate, step_angle, step_roll, ankle_torque)))
    shape = arrs[0].shape
    w0, ph0, rh0, s, r, tau = (a.ravel() for a in arrs)
    n = w0.size
    out = [np.full(n, np.nan) for _ in range(4)]
    reason = np.full(n, INVALID, dtype=np.int8)
    iv = np.nonzero(_valid(w0, ph0, rh0, s, r, tau, p))[0]
    if iv.size:
        keys = np.stack([w0[iv], ph0[iv], rh0[iv], tau[iv]], axis=1)
        uniq, gidx = np.unique(keys, axis=0, return_inverse=True)
        gidx = gidx.ravel()
        G = uniq.shape[0]
        s_ax, si = np.unique(s[iv], return_inverse=True)
        r_ax, ri = np.unique(r[iv], return_inverse=True)
        budget = 4 * iv.size + 10_000
        if G * s_ax.size * r_ax.size > budget:
            # each group's own hip angles (a local search's candidates: a few around each optimum)
            s_ax, si = _group_axis(gidx, s[iv], G)
            r_ax, ri = _group_axis(gidx, r[iv], G)
        if G * s_ax.shape[-1] * r_ax.shape[-1] > budget:
            # scattered hip angles: each input is its own group (nothing to share)
            res = _diag_groups(keys, s[iv], r[iv], p, dtype, chunk)
            for o, v in zip(out, res[:4]):
                o[iv] = v
            reason[iv] = res[4]
        else:
            res = step_groups(uniq[:, 0], uniq[:, 1], uniq[:, 2], uniq[:, 3], s_ax, r_ax, p, dtype, chunk)
            for o, v in zip(out, res[:4]):
                o[iv] = v[gidx, si.ravel(), ri.ravel()]
            reason[iv] = res.reason[gidx, si.ravel(), ri.ravel()]
    return RollStepResult(*(o.reshape(shape) for o in out), reason.reshape(shape))


def _group_axis(group, x, G: int):
    """Each group's sorted distinct values of ``x``: (axes (G, n) padded with the group's largest, rank of each x).

    ``group`` (N,) in 0..G-1 names each input's group; every group has at least one input.
    """
    order = np.lexsort((x, group))
    gs, xs = group[order], x[order]
    new = np.ones(xs.size, dtype=bool)
    new[1:] = (gs[1:] != gs[:-1]) | (xs[1:] != xs[:-1])
    uid = np.cumsum(new) - 1                       # distinct (group, value) of each sorted input
    ug, ux = gs[new], xs[new]
    counts = np.bincount(ug, minlength=G)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank_u = np.arange(ug.size) - first[ug]
    axes = np.repeat(ux[first + counts - 1][:, None], counts.max(), axis=1)
    axes[ug, rank_u] = ux
    rank = np.empty(x.size, dtype=np.int64)
    rank[order] = rank_u[uid]
    return axes, rank


def _diag_groups(keys, s, r, p, dtype, chunk):
    """Step map of inputs that share nothing: keys (n, 4) = (w0, roll, rate, tau), one pair each."""
    G = keys.shape[0]
    levels, rec, stop = _phase1_levels(keys[:, 0], keys[:, 1], keys[:, 2], keys[:, 3], p, dtype,
                                       p.max_touchdown_pitch)
    out = [np.full(G, np.nan) for _ in range(4)]
    reason = np.empty(G, dtype=np.int8)
    vals = [np.empty(G) for _ in range(5)]
    # read off each group's own pair: loop over unique pairs to keep it vectorised
    pairs, inv = np.unique(np.stack([s, r], axis=1), axis=0, return_inverse=True)
    inv = inv.ravel()
    for k in range(pairs.shape[0]):
        m = np.nonzero(inv == k)[0]
        res = _readoff(levels, rec[m], stop[m], keys[m, 3], pairs[k:k + 1, 0], pairs[k:k + 1, 1], p)
        reason[m] = res[0][:, 0, 0]
        for v, x in zip(vals, res[1:]):
            v[m] = x[:, 0, 0]
    ok = np.nonzero(reason == -1)[0]
    th_p, ph_p, om_p, rh_p = impact(vals[1][ok], vals[2][ok], vals[3][ok], vals[4][ok], s[ok], r[ok], p)
    r2, t2, w1, ph1, rh1 = _phase2(th_p, ph_p, om_p, rh_p, keys[ok, 3], p.max_step_time - vals[0][ok],
                                   p, dtype, pool=chunk)
    reason[ok] = r2
    good = ok[r2 == OK]
    sub = r2 == OK
    out[0][good], out[1][good], out[2][good] = w1[sub], ph1[sub], rh1[sub]
    out[3][good] = vals[0][good] + t2[sub]
    return out + [reason]


def mirror(roll, roll_rate, step_roll=None):
    """The mirror image across the walking plane: roll quantities change sign."""
    return tuple(-np.asarray(a) for a in (roll, roll_rate, step_roll) if a is not None)


# --- the 1 ms simulator's hooks -------------------------------------------------

@dataclass
class RollHipState(HipState):
    """HipState plus roll (angles from vertical; + roll and + y = to the right)."""

    stance_roll: float = 0.0       # rad, hip to the right of the stance foot when +
    stance_roll_rate: float = 0.0  # rad/s
    hip_roll: float = 0.0          # rad, swing-leg roll hip angle (display ramp to step_roll)
    hip_y: float = 0.0             # m, lateral hip position, + right
    hip_vy: float = 0.0            # m/s, lateral hip velocity, + right
    foot_y: float = 0.0            # m, lateral stance foot position, + right


class RollHooks(SimulatorHooks):
    """The 3D walker with roll in the 1 ms simulator core: x = phi, the third action the step roll.

    World frame of the positions: x forward, y to the right, z up.  Stance
    legs alternate left and right in name only (``stance_side``): the model
    has no hip width and identical legs (``docs/roll_model.md``).
    """

    params_type = RollParams
    title = "the walker with roll"
    extra = ("phi", "rho")
    top_name = "last_top_roll"
    action_name = "step_roll"
    lateral_pushes = True
    terrain = True
    reasons = REASONS
    dh = 0.0    # m, the current step's foothold above the stance foot (set by touchdown())

    def initial(self, roll: float = 0.0, roll_rate: float = 0.0):
        """Stance roll ``roll`` (rad) and ``roll_rate`` (rad/s) within the TOP state's ranges."""
        p = self.p
        return (within("initial roll", roll, p.max_roll, "rad"),
                within("initial roll rate", roll_rate, p.max_roll_rate, "rad/s"), 0.0)

    def action(self, step_roll: float = 0.0):
        """``step_roll`` (rad, |.| <= 0.5): swing roll hip angle at touchdown, + = foot to the right."""
        m = self.p.max_step_roll
        return max(-m, min(m, within("step_roll", step_roll, m, "rad", 1e-9)))

    def accel(self, tau, step_angle, action):
        p, sin, cos = self.p, math.sin, math.cos

        def acc(y):
            th, ph, om, rh = y
            return stance_accel(sin(th), cos(th), sin(ph), cos(ph), om, rh, tau, p)
        return acc

    def touchdown(self, sim) -> Touchdown:
        """The swing foot's height ``G`` over the foothold (``G - dh/l``); at TOP at or below it: a fall.

        On flat ground (dh = 0) a foot at or below the ground at TOP is
        ``no_touchdown``; on terrain, a foothold at or above the swing foot at
        TOP is ``tripped`` (the planar walker's reason).
        """
        A, B, C = (float(c) for c in guard_coefficients(sim.step_angle, sim.step_roll))
        sin, cos = math.sin, math.cos
        self.dh = dh = height_change(sim)
        g0 = dh / self.p.leg_length      # 0.0 on flat ground: x - 0.0 is x, bit for bit

        def guard(y):
            return cos(y[1]) * (A * cos(y[0]) - B * sin(y[0])) - C * sin(y[1]) - g0

        def rate(y):
            th, ph, om, rh = y
            lin = A * cos(th) - B * sin(th)
            return cos(ph) * (-A * sin(th) - B * cos(th)) * om - (sin(ph) * lin + C * cos(ph)) * rh

        scuffs = sim.theta == 0.0 and guard(sim.y) <= 0.0   # the swing foot would scuff at TOP
        fall = REASONS[TRIPPED if dh != 0.0 else NO_TOUCHDOWN] if scuffs else ""
        return Touchdown(0.5 * sim.step_angle, guard, rate, fall=fall)

    def impact(self, sim, y, td):
        l = self.p.leg_length
        th, ph = y[0], y[1]
        hx = sim.foot_x + l * math.sin(th)
        hy = sim.foot_y + l * math.cos(th) * math.sin(ph)
        th_p, ph_p, om_p, rh_p = (float(v) for v in impact(th, ph, y[2], y[3], sim.step_angle,
                                                          sim.step_roll, self.p))
        foot = (hx - l * math.sin(th_p), hy - l * math.cos(th_p) * math.sin(ph_p), sim.foot_z + height_change(sim))
        return (th_p, ph_p, om_p, rh_p), foot

    def fell(self, phase, y):
        """``no_touchdown`` past ``max_touchdown_pitch`` in phase 1 (``missed_foothold`` when the
        foothold is lower than the stance foot); ``fell_sideways`` at RUNAWAY_ROLL."""
        if phase == 1 and y[0] > self.p.max_touchdown_pitch:
            return REASONS[MISSED_FOOTHOLD if self.dh < 0.0 else NO_TOUCHDOWN]
        return REASONS[FELL_SIDEWAYS] if abs(y[1]) >= RUNAWAY_ROLL else ""

    def fell_at_event(self, y):
        return REASONS[FELL_SIDEWAYS] if abs(y[1]) >= self.p.fall_roll else ""

    def fell_after_impact(self, y):
        """``landed_past_top`` when the new stance leg is at or past vertical (no TOP on it)."""
        return REASONS[LANDED_PAST_TOP] if y[0] >= 0.0 else ""

    def push(self, y, impulse, lateral):
        d_omega, d_rho = push_velocity_change(y[0], y[1], impulse, lateral, self.p)
        d_omega, d_rho = float(d_omega), float(d_rho)
        return (y[0], y[1], y[2] + d_omega, y[3] + d_rho), d_omega, d_rho

    def hip_state(self, sim) -> RollHipState:
        l = self.p.leg_length
        th, ph, om, rh = sim.y
        st, ct, sp, cp = math.sin(th), math.cos(th), math.sin(ph), math.cos(ph)
        vx = l * ct * om
        vy = l * (cp * ct * rh - st * sp * om)
        vz = -l * (st * cp * om + ct * sp * rh)
        return RollHipState(th, om, 2.0 * th, 2.0 * om, sim.foot_x + l * st, sim.foot_z + l * ct * cp, vx, vz,
                            sim.foot_x, sim.foot_z, stance_roll=ph, stance_roll_rate=rh,
                            hip_roll=float(swing_hip_roll(th, sim.step_angle, sim.step_roll)),
                            hip_y=sim.foot_y + l * ct * sp, hip_vy=vy, foot_y=sim.foot_y)


HOOKS = RollHooks
