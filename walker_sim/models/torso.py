"""Planar compass-gait walker with a torso (paper Section V).

The 1 kg of the planar walker is split into a point mass ``m_h = 0.5 kg`` at the
hip and a torso point mass ``m_t = 0.5 kg`` on a massless rod ``r = 0.5 m``
above the hip.  Legs are massless and ``l = 1 m``; ``g = 9.81``; 1 ms RK4.
A PD servo on the hip torque (between the stance leg and the torso) holds the
torso at a desired angle from vertical.  All physics of this walker lives
here and is used by both the 1 ms simulator (:class:`walker_sim.simulator.TorsoSimulator`,
through :class:`TorsoHooks`) and the DP solver (the torso problem).

State and action conventions (SI units, angles from vertical, + = forward):

=====  ================  ======  ===============  ===================================
index  name              unit    range            meaning
=====  ================  ======  ===============  ===================================
q[0]   ``theta``         rad     (-pi/2, pi/2)    stance leg, + = hip ahead of the foot
q[1]   ``psi``           rad     (-pi/2, pi/2)    torso, + = leaning forward
q'[0]  ``omega``         rad/s   any              d theta / dt
q'[1]  ``nu``            rad/s   any              d psi / dt
TOP    ``pitch_rate``    rad/s   [0, 3]           omega when theta = 0 (Poincare state)
TOP    ``torso_angle``   rad     [-1, 1]          psi at TOP (Poincare state; the torso
                                                  rate at TOP is dropped, paper Sec. V)
u[0]   ``step_angle``    rad     (0, 1)           swing leg relative to stance at
                                                  touchdown (phi)
u[1]   ``ankle_torque``  N m     [-1, 1]          stance ankle, + accelerates forward
u[2]   ``torso_target``  rad     [-1, 1]          desired torso angle psi_d of the servo
=====  ================  ======  ===============  ===================================

Hybrid dynamics (derivation in ``docs/torso_model.md``), with
``M = m_h + m_t``, ``S = sin(theta - psi)``, ``C = cos(theta - psi)``:

* hip torque ``u = P (psi_d - psi) - D nu`` (P = 190 N m/rad, D = 20 N m s/rad),
  acting on the torso (+u) and on the stance leg (-u); the ankle torque
  ``tau`` acts on the stance leg;
* stance dynamics (Lagrange)::

      M l^2 theta'' + m_t l r C psi''  = tau - u + M g l sin(theta) - m_t l r S nu^2
      m_t l r C theta'' + m_t r^2 psi'' =   u   + m_t g r sin(psi)  + m_t l r S omega^2

* touchdown guard: ``theta = phi / 2`` on flat ground; on uneven ground, with
  the next foothold ``dh`` above the stance foot, the planar walker's
  ``theta_td = phi/2 - asin(dh / (2 l sin(phi/2)))`` (the legs are the same
  massless legs; :func:`walker_sim.models.planar.foothold_touchdown`);
* impact map: the massless swing leg lands; the impulse passes through the
  new foot and along the new leg into the hip, and the hip joint transmits no
  impulsive torque, so the angular momentum of the whole walker about the new
  foot and of the torso about the hip are conserved::

      omega+ = omega- (M cos(phi) - m_t C+ C-) / (M - m_t C+^2)
      nu+    = nu- + (l / r) (C- omega- - C+ omega+)

  with ``C- = cos(theta- - psi)``, ``C+ = cos(theta+ - psi)`` at the touchdown
  pitch ``theta-`` (phi/2 on flat ground, theta_td on terrain);
  theta+ = theta- - phi;
* energy ``E = 1/2 q'^T M(q) q' + M g l cos(theta) + m_t g r cos(psi) - tau theta``
  (conserved when the hip torque is zero).

With ``m_t r^2 = 0`` (no torso inertia) the model is exactly the planar walker
of mass ``M``; the torso angle then follows the servo as a first-order lag.

The TOP-to-TOP step map has no closed form: :func:`step_map` integrates the
stance dynamics with the same 1 ms RK4 as the simulator, vectorised over
trajectories, and locates touchdown and TOP inside a step by cubic Hermite
interpolation.  The phase before touchdown does not depend on the step angle,
so it is integrated once per (state, ankle torque, torso target) and every
requested touchdown angle ``phi/2`` is read off as the trajectory crosses it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import planar
from .hermite import _hermite, _hermite_cross
from .hooks import HipState, SimulatorHooks, within
from .planar import FELL_BACK, INVALID, NO_TOP, OK, TOO_FAST  # noqa: F401  (re-exported)
from .planar import PlanarParams, StepResult
from .planar import forward_speed, touchdown_guard  # noqa: F401  (the same geometry)

TORSO_FELL = 5     # the torso reached the horizontal (|psi| >= pi/2): it fell over the hip
# On uneven ground (walker_sim.perturbations.Terrain), the planar walker's terrain falls (same geometry):
TRIPPED = 6          # the next foothold is above the swing foot at TOP
MISSED_FOOTHOLD = 7  # the next foothold is below the lowest reach of the swing foot
REASONS = planar.REASONS + ("torso_fell",) + planar.TERRAIN_REASONS[len(planar.REASONS):]

# Wall time spent in each phase of the step map since the last reset_profile() (read by the benchmark).
PROFILE = {"phase1_s": 0.0, "phase2_s": 0.0, "groups": 0, "phase2_trajectories": 0}


def reset_profile() -> None:
    PROFILE.update(phase1_s=0.0, phase2_s=0.0, groups=0, phase2_trajectories=0)


@dataclass(frozen=True)
class TorsoParams:
    """Physical parameters of the walker with a torso (paper Section V)."""

    hip_mass: float = 0.5          # kg, point mass at the hip
    torso_mass: float = 0.5        # kg, torso point mass
    torso_length: float = 0.5      # m, hip to torso point mass
    leg_length: float = 1.0        # m, massless legs
    gravity: float = 9.81          # m/s^2
    dt: float = 0.001              # s, integration step
    torso_kp: float = 190.0        # N m / rad, P gain of the torso servo
    torso_kd: float = 20.0         # N m s / rad, D gain of the torso servo
    max_pitch_rate: float = 3.0    # rad/s, TOP state range upper bound (foot lift-off)
    max_step_angle: float = 1.0    # rad, exclusive bound (friction cone on landing)
    max_ankle_torque: float = 1.0  # N m, |tau| bound (centre of pressure in a 20 cm foot)
    max_torso_angle: float = 1.0   # rad, |psi| bound of the TOP state and of psi_d (validation)
    max_step_time: float = 4.0     # s, a step that has not reached TOP by then is NO_TOP

    @property
    def total_mass(self) -> float:
        return self.hip_mass + self.torso_mass

    @property
    def torso_inertia(self) -> float:
        """m_t r^2, kg m^2 (zero: the torso is massless or at the hip)."""
        return self.torso_mass * self.torso_length ** 2

    @property
    def degenerate(self) -> bool:
        """True when the torso has no inertia and the walker is the planar one."""
        return self.torso_inertia == 0.0

    def planar(self) -> planar.PlanarParams:
        """The planar walker with all the mass at the hip (the zero-torso limit)."""
        return planar.PlanarParams(mass=self.total_mass, leg_length=self.leg_length,
                                   gravity=self.gravity, dt=self.dt,
                                   max_pitch_rate=self.max_pitch_rate,
                                   max_step_angle=self.max_step_angle,
                                   max_ankle_torque=self.max_ankle_torque)

    to_dict = PlanarParams.to_dict


class TorsoStepResult(NamedTuple):
    """Outcome of one TOP-to-TOP step (arrays shaped like the broadcast inputs)."""

    next_pitch_rate: np.ndarray  # rad/s at the next TOP (nan where failed)
    next_torso_angle: np.ndarray  # rad at the next TOP (nan where failed)
    next_torso_rate: np.ndarray  # rad/s at the next TOP (nan where failed)
    step_time: np.ndarray        # s from TOP to TOP (nan where failed)
    reason: np.ndarray           # int8 failure reason, OK = 0

    fell = StepResult.fell


# --- hybrid dynamics pieces ----------------------------------------------------

def hip_torque(psi, nu, torso_target, p: TorsoParams = TorsoParams()):
    """PD servo: u = P (psi_d - psi) - D nu (N m, + pushes the torso forward)."""
    return p.torso_kp * (torso_target - psi) - p.torso_kd * nu


def mass_matrix(theta, psi, p: TorsoParams = TorsoParams()):
    """M(q) of the kinetic energy 1/2 q'^T M q' in (theta, psi): returns (m11, m12, m22)."""
    l, r, mt = p.leg_length, p.torso_length, p.torso_mass
    return p.total_mass * l * l, mt * l * r * np.cos(theta - psi), mt * r * r


def stance_accel(st, ct, sp, cp, psi, omega, nu, tau, psi_d, p: TorsoParams):
    """(theta'', psi'') from the sines and cosines of theta and psi (scalars or arrays).

    The integrators' form of the stance dynamics: the 1 ms simulator and the
    vectorised step map both call it.
    """
    if p.degenerate:
        l, M, g = p.leg_length, p.total_mass, p.gravity
        # no torso inertia: the servo torque is zero and psi' = (P/D)(psi_d - psi);
        # the integrator carries that rate in ``nu``, whose derivative is -(P/D) nu
        k = p.torso_kp / p.torso_kd if p.torso_kd > 0 else 0.0
        return (tau + M * g * l * st) / (M * l * l), -k * nu
    S = st * cp - ct * sp
    C = ct * cp + st * sp
    u = p.torso_kp * (psi_d - psi) - p.torso_kd * nu
    # the 2x2 mass-matrix system solved for (theta'', psi'')
    l, r = p.leg_length, p.torso_length
    mh, mt, M, g = p.hip_mass, p.torso_mass, p.total_mass, p.gravity
    mS = (mt * l * r) * S
    b1 = (tau - u) + (M * g * l) * st - mS * (nu * nu)
    b2 = u + (mt * g * r) * sp + mS * (omega * omega)
    inv = 1.0 / (mh + mt * (S * S))
    a_theta = (b1 - (l / r) * (C * b2)) * inv
    if l != 1.0:
        a_theta = a_theta * (1.0 / (l * l))
    a_psi = ((M * l) * b2 - (mt * r) * (C * b1)) * (inv * (1.0 / (mt * l * r * r)))
    return a_theta, a_psi


def stance_acceleration(theta, psi, omega, nu, tau, torso_target, p: TorsoParams = TorsoParams()):
    """(theta'', psi'') of the stance dynamics with the torso servo and ankle torque."""
    theta = np.asarray(theta, dtype=float)
    psi = np.asarray(psi, dtype=float)
    return stance_accel(np.sin(theta), np.cos(theta), np.sin(psi), np.cos(psi), psi,
                  np.asarray(omega, dtype=float), np.asarray(nu, dtype=float), tau, torso_target, p)


def impact(theta, omega, psi, nu, step_angle, p: TorsoParams = TorsoParams()):
    """Impact map at touchdown: returns (theta+, omega+, psi+, nu+) on the new stance leg.

    Conserved: the walker's angular momentum about the new foot and the
    torso's angular momentum about the hip (see the module docstring).
    ``theta`` is the touchdown pitch: ``phi/2`` on flat ground, the foothold's
    ``theta_td`` on terrain (the new foot is then ``dh`` above the old one;
    the momenta about it do not depend on ``dh``, only on the leg angles).
    """
    theta_p = theta - step_angle
    if p.degenerate:
        return theta_p, omega * np.cos(step_angle), psi, nu
    M, mt, l, r = p.total_mass, p.torso_mass, p.leg_length, p.torso_length
    cm = np.cos(theta - psi)
    cp = np.cos(theta_p - psi)
    omega_p = omega * (M * np.cos(step_angle) - mt * cp * cm) / (M - mt * cp * cp)
    nu_p = nu + (l / r) * (cm * omega - cp * omega_p)
    return theta_p, omega_p, psi, nu_p


def push_velocity_change(theta, psi, impulse, p: TorsoParams = TorsoParams()):
    """(delta omega, delta nu) in rad/s from a horizontal impulse ``impulse`` (N s, + forward) on the hip.

    The stance foot is pinned and the legs are massless, so the impulse acts
    on the generalised coordinates (theta, psi) through the hip's Jacobian:
    ``Q = (l cos(theta) J, 0)`` and ``M(q) delta q' = Q``.  The torso is
    coupled through ``m12``: it rotates backwards when the hip is pushed
    forwards.  Without torso inertia this is the planar
    ``J cos(theta) / (m l)``.
    """
    q = p.leg_length * np.cos(theta) * impulse
    m11, m12, m22 = mass_matrix(theta, psi, p)
    if p.degenerate:
        return q / m11, 0.0 * q
    det = m11 * m22 - m12 * m12
    return m22 * q / det, -m12 * q / det


def kinetic_energy(theta, psi, omega, nu, p: TorsoParams = TorsoParams()):
    m11, m12, m22 = mass_matrix(theta, psi, p)
    return 0.5 * m11 * omega ** 2 + m12 * omega * nu + 0.5 * m22 * nu ** 2


def energy(theta, psi, omega, nu, tau=0.0, p: TorsoParams = TorsoParams()):
    """Mechanical energy (J) about the stance foot; ``-tau theta`` is the ankle torque's potential."""
    l, r, g = p.leg_length, p.torso_length, p.gravity
    return (kinetic_energy(theta, psi, omega, nu, p) + p.total_mass * g * l * np.cos(theta)
            + p.torso_mass * g * r * np.cos(psi) - tau * theta)


def angular_momentum_about_foot(theta, psi, omega, nu, p: TorsoParams = TorsoParams()):
    """Angular momentum of the walker about its stance foot (kg m^2/s, + forward)."""
    m11, m12, m22 = mass_matrix(theta, psi, p)
    return m11 * omega + m12 * (omega + nu) + m22 * nu


def torso_momentum_about_hip(theta, psi, omega, nu, p: TorsoParams = TorsoParams()):
    """Angular momentum of the torso point mass about the hip (kg m^2/s, + forward)."""
    _, m12, m22 = mass_matrix(theta, psi, p)
    return m12 * omega + m22 * nu


def positions(theta, psi, foot_x=0.0, p: TorsoParams = TorsoParams()):
    """Hip and torso point (x forward, z up) in metres for a stance foot at ``foot_x``."""
    hx = foot_x + p.leg_length * np.sin(theta)
    hz = p.leg_length * np.cos(theta)
    return (hx, hz), (hx + p.torso_length * np.sin(psi), hz + p.torso_length * np.cos(psi))


# --- vectorised 1 ms RK4 -------------------------------------------------------

class _Traj:
    """Structure of arrays for a batch of trajectories being integrated."""

    __slots__ = ("th", "ps", "om", "nu", "st", "ct", "sp", "cp", "ath", "aps", "tau", "psd")

    def __init__(self, th, ps, om, nu, tau, psd, p):
        self.th, self.ps, self.om, self.nu, self.tau, self.psd = th, ps, om, nu, tau, psd
        self.refresh(p)

    def refresh(self, p):
        self.st, self.ct = np.sin(self.th), np.cos(self.th)
        self.sp, self.cp = np.sin(self.ps), np.cos(self.ps)
        self.ath, self.aps = stance_accel(self.st, self.ct, self.sp, self.cp, self.ps, self.om, self.nu,
                                    self.tau, self.psd, p)

    def take(self, keep):
        for name in self.__slots__:
            setattr(self, name, getattr(self, name)[keep])


_mul, _add, _sub = np.multiply, np.add, np.subtract


class _Kernel:
    """One classic RK4 step of length h for every trajectory, written into preallocated buffers.

    k1 is the acceleration stored with the state (the previous step's end
    evaluation), so each step costs three stage evaluations plus one at the
    new state, which is also the end derivative used for Hermite crossings.
    The sines and cosines of a stage come from those at the start by the
    series of ``_rot`` (error below 1e-11 for the increments of a 1 ms stage).
    numpy allocates a fresh array for each temporary of an expression; the
    hot loop uses ``out=`` and views of fixed buffers instead (measured 10-15 %
    less CPU time on 10^5-element batches than the same step written as
    expressions).  Two sets of state buffers alternate between steps, so a
    step never overwrites its input.
    """

    def __init__(self, capacity: int, dtype, p: TorsoParams):
        self.dtype = dtype
        self.work = [np.empty(capacity, dtype) for _ in range(30)]
        self.state = [[np.empty(capacity, dtype) for _ in range(10)] for _ in range(2)]
        self.flip = 0
        l, r = p.leg_length, p.torso_length
        self.degenerate = p.degenerate
        if p.degenerate:  # the operations of stance_accel's torso-less limit
            M = p.total_mass
            self.c = (M * p.gravity * l, M * l * l, p.torso_kp / p.torso_kd if p.torso_kd > 0 else 0.0)
            return
        mh, mt, M, g = p.hip_mass, p.torso_mass, p.total_mass, p.gravity
        self.c = (mt * l * r, M * g * l, mt * g * r, mh, mt, l / r, 1.0 / (l * l), M * l, mt * r,
                  1.0 / (mt * l * r * r), p.torso_kp, p.torso_kd)

    def _accel(self, st, ct, sp, cp, ps, om, nu, tau, ppd, at, ap, n):
        if self.degenerate:
            Mgl, Ml2, k = self.c
            _mul(st, Mgl, out=at)
            _add(tau, at, out=at)
            np.divide(at, Ml2, out=at)
            _mul(nu, -k, out=ap)
            return
        mlr, Mgl, mtgr, mh, mt, lr, il2, Ml, mtr, ipsi, kp, kd = self.c
        S, C, u, t1, t2, b1, b2, inv = (x[:n] for x in self.work[22:30])
        _mul(st, cp, out=S); _mul(ct, sp, out=t1); _sub(S, t1, out=S)
        _mul(ct, cp, out=C); _mul(st, sp, out=t1); _add(C, t1, out=C)
        _mul(ps, -kp, out=u); _add(u, ppd, out=u); _mul(nu, kd, out=t1); _sub(u, t1, out=u)
        _mul(S, mlr, out=t2)
        _sub(tau, u, out=b1); _mul(st, Mgl, out=t1); _add(b1, t1, out=b1)
        _mul(nu, nu, out=t1); _mul(t1, t2, out=t1); _sub(b1, t1, out=b1)
        _mul(sp, mtgr, out=b2); _add(b2, u, out=b2)
        _mul(om, om, out=t1); _mul(t1, t2, out=t1); _add(b2, t1, out=b2)
        _mul(S, S, out=inv); _mul(inv, mt, out=inv); _add(inv, mh, out=inv); np.reciprocal(inv, out=inv)
        _mul(C, b2, out=t1); _mul(t1, lr, out=t1); _sub(b1, t1, out=at); _mul(at, inv, out=at)
        if il2 != 1.0:
            _mul(at, il2, out=at)
        _mul(C, b1, out=t1); _mul(t1, mtr, out=t1); _mul(b2, Ml, out=ap); _sub(ap, t1, out=ap)
        _mul(inv, ipsi, out=inv); _mul(ap, inv, out=ap)

    def _rot(self, s, c, d, so, co, n):
        d2, sd, cd, t = (x[:n] for x in self.work[18:22])
        _mul(d, d, out=d2)
        _mul(d2, -1.0 / 120.0, out=sd); _add(sd, 1.0 / 6.0, out=sd); _mul(sd, d2, out=sd)
        _sub(1.0, sd, out=sd); _mul(sd, d, out=sd)
        _mul(d2, -1.0 / 24.0, out=cd); _add(cd, 0.5, out=cd); _mul(cd, d2, out=cd); _sub(1.0, cd, out=cd)
        _mul(s, cd, out=so); _mul(c, sd, out=t); _add(so, t, out=so)
        _mul(c, cd, out=co); _mul(s, sd, out=t); _sub(co, t, out=co)

    def step(self, tr: _Traj, h, p: TorsoParams) -> _Traj:
        n = tr.th.size
        w = [x[:n] for x in self.work[:18]]
        om2, nu2, om3, nu3, om4, nu4, a2t, a2p, a3t, a3p, a4t, a4p, sts, cts, sps, cps, pss, d = w
        th, ps, om, nu = tr.th, tr.ps, tr.om, tr.nu
        tau = tr.tau
        ppd = np.multiply(tr.psd, p.torso_kp)  # small: one array per step
        hh = 0.5 * h
        for (omA, nuA, dA, omB, nuB, aBt, aBp, kin_t, kin_p, hk) in (
                (om, nu, hh, om2, nu2, a2t, a2p, tr.ath, tr.aps, hh),
                (om2, nu2, hh, om3, nu3, a3t, a3p, a2t, a2p, hh),
                (om3, nu3, h, om4, nu4, a4t, a4p, a3t, a3p, h)):
            _mul(kin_t, hk, out=omB); _add(omB, om, out=omB)
            _mul(kin_p, hk, out=nuB); _add(nuB, nu, out=nuB)
            _mul(omA, dA, out=d); self._rot(tr.st, tr.ct, d, sts, cts, n)
            _mul(nuA, dA, out=d); self._rot(tr.sp, tr.cp, d, sps, cps, n); _add(ps, d, out=pss)
            self._accel(sts, cts, sps, cps, pss, omB, nuB, tau, ppd, aBt, aBp, n)
        out = [x[:n] for x in self.state[self.flip]]
        self.flip ^= 1
        th1, ps1, om1, nu1, st1, ct1, sp1, cp1, at1, ap1 = out
        h6 = h / 6.0
        for x0, k1, k2, k3, k4, dst in ((th, om, om2, om3, om4, th1), (ps, nu, nu2, nu3, nu4, ps1),
                                        (om, tr.ath, a2t, a3t, a4t, om1), (nu, tr.aps, a2p, a3p, a4p, nu1)):
            _add(k2, k3, out=d); _mul(d, 2.0, out=d); _add(d, k1, out=d); _add(d, k4, out=d)
            _mul(d, h6, out=d); _add(x0, d, out=dst)
        np.sin(th1, out=st1); np.cos(th1, out=ct1); np.sin(ps1, out=sp1); np.cos(ps1, out=cp1)
        self._accel(st1, ct1, sp1, cp1, ps1, om1, nu1, tau, ppd, at1, ap1, n)
        new = _Traj.__new__(_Traj)
        new.th, new.ps, new.om, new.nu = th1, ps1, om1, nu1
        new.st, new.ct, new.sp, new.cp, new.ath, new.aps = st1, ct1, sp1, cp1, at1, ap1
        new.tau, new.psd = tau, tr.psd
        return new


def _at(a: _Traj, b: _Traj, idx, s, h):
    """(omega, psi, nu) at fraction s of the step a -> b for the trajectories ``idx``."""
    om = _hermite(a.om[idx], a.ath[idx], b.om[idx], b.ath[idx], s, h)
    ps = _hermite(a.ps[idx], a.nu[idx], b.ps[idx], b.nu[idx], s, h)
    nu = _hermite(a.nu[idx], a.aps[idx], b.nu[idx], b.aps[idx], s, h)
    return om, ps, nu


def _phase1(w0, psi0, nu0, tau, psid, gstart, gend, targets, p, dtype):
    """Integrate each group from TOP until it has crossed all its touchdown angles.

    Groups g own the inputs gstart[g]:gend[g] of ``targets`` (phi/2, ascending
    within a group).  Returns per input: reason, crossing time, omega-, psi-, nu-.
    """
    n_in = targets.size
    reason = np.full(n_in, -1, dtype=np.int8)
    t_cross, om_m, ps_m, nu_m = (np.full(n_in, np.nan) for _ in range(4))
    h = dtype(p.dt)
    tgt = targets.astype(dtype)
    rows = np.arange(w0.size)                    # group index of each batch row
    ptr = gstart.copy()
    end = gend.copy()
    tr = _Traj(np.zeros(w0.size, dtype), psi0.astype(dtype), w0.astype(dtype), nu0.astype(dtype),
               tau.astype(dtype), psid.astype(dtype), p)
    # a start from standing must be pushed forward
    stuck = (tr.om == 0) & (tr.ath <= 0)
    group_reason = np.zeros(w0.size, dtype=np.int8)
    group_reason[stuck] = FELL_BACK
    keep = np.nonzero(~stuck & (ptr < end))[0]
    tr.take(keep)
    rows, ptr, end = rows[keep], ptr[keep], end[keep]
    n_steps = int(np.ceil(p.max_step_time / p.dt))
    kernel = _Kernel(max(rows.size, 1), dtype, p)
    for n in range(n_steps):
        if rows.size == 0:
            break
        new = kernel.step(tr, h, p)
        # touchdown crossings (one step may cross several requested angles)
        pending = np.ones(rows.size, dtype=bool)
        while True:
            cand = np.nonzero(pending & (ptr < end))[0]
            if cand.size == 0:
                break
            tgt_c = tgt[ptr[cand]]
            hit = new.th[cand] >= tgt_c
            cand, tgt_c = cand[hit], tgt_c[hit]
            pending[:] = False
            if cand.size == 0:
                break
            s = _hermite_cross(tr.th[cand], tr.om[cand], new.th[cand], new.om[cand], tgt_c, h)
            om, ps, nu = _at(tr, new, cand, s, h)
            k = ptr[cand]
            t_cross[k] = (n + s.astype(float)) * p.dt
            om_m[k], ps_m[k], nu_m[k] = om, ps, nu
            reason[k] = OK
            ptr[cand] += 1
            pending[cand] = True
        fail = np.zeros(rows.size, dtype=np.int8)
        fail[(new.om <= 0) | (new.th < 0)] = FELL_BACK
        fail[np.abs(new.ps) >= 0.5 * np.pi] = TORSO_FELL
        done = (ptr >= end) | (fail != 0)
        if done.any():
            group_reason[rows[fail != 0]] = fail[fail != 0]
            keep = np.nonzero(~done)[0]
            new.take(keep)
            rows, ptr, end = rows[keep], ptr[keep], end[keep]
        tr = new
    else:
        group_reason[rows] = NO_TOP  # out of time before touchdown
    # inputs never crossed: the reason their group stopped
    never = reason < 0
    if never.any():
        gid = np.repeat(np.arange(w0.size), gend - gstart)
        reason[never] = group_reason[gid[never]]
        reason[never & (reason == OK)] = NO_TOP
    return reason, t_cross, om_m, ps_m, nu_m


def _concat(a: _Traj, b: _Traj) -> _Traj:
    out = _Traj.__new__(_Traj)
    for name in _Traj.__slots__:
        setattr(out, name, np.concatenate([getattr(a, name), getattr(b, name)]))
    return out


def _phase2(omega, psi, nu, tau, psid, half_phi, t_left, p, dtype, pool: int = 200_000):
    """Integrate from touchdown (theta = -phi/2) to the next TOP (theta = 0).

    Streaming: a pool of at most ``pool`` trajectories is integrated; rows that
    reach TOP or fail leave it, and pending rows are added whenever it has
    shrunk to three quarters, so the arrays stay large (numpy's per-call
    overhead stays small) and only still-running trajectories are integrated.
    """
    n = omega.size
    reason = np.full(n, NO_TOP, dtype=np.int8)
    t_top, om_t, ps_t, nu_t = (np.full(n, np.nan) for _ in range(4))
    h = dtype(p.dt)
    queue = np.nonzero(omega > 0)[0]      # omega+ <= 0: never reaches TOP (NO_TOP)
    q = 0
    rows = np.empty(0, dtype=np.int64)
    kstep = np.empty(0, dtype=np.int32)
    tr = None
    kernel = _Kernel(max(min(pool, queue.size), 1), dtype, p)
    while True:
        if q < queue.size and rows.size < 0.75 * pool:
            add = queue[q:q + pool - rows.size]
            q += add.size
            fresh = _Traj((-half_phi[add]).astype(dtype), psi[add].astype(dtype),
                          omega[add].astype(dtype), nu[add].astype(dtype),
                          tau[add].astype(dtype), psid[add].astype(dtype), p)
            tr = fresh if tr is None or rows.size == 0 else _concat(tr, fresh)
            rows = np.concatenate([rows, add])
            kstep = np.concatenate([kstep, np.zeros(add.size, dtype=np.int32)])
        if rows.size == 0:
            break
        new = kernel.step(tr, h, p)
        kstep += 1
        top = new.th >= 0
        fail = np.zeros(rows.size, dtype=np.int8)
        fail[(new.om <= 0) & ~top] = NO_TOP
        fail[np.abs(new.ps) >= 0.5 * np.pi] = TORSO_FELL
        fail[kstep * p.dt > t_left[rows]] = NO_TOP
        idx = np.nonzero(top & (fail == 0))[0]
        if idx.size:
            s = _hermite_cross(tr.th[idx], tr.om[idx], new.th[idx], new.om[idx], 0.0, h)
            om, ps, nu_ = _at(tr, new, idx, s, h)
            r = rows[idx]
            t_top[r] = (kstep[idx] - 1 + s.astype(float)) * p.dt
            om_t[r], ps_t[r], nu_t[r] = om, ps, nu_
            reason[r] = np.where(om > p.max_pitch_rate, TOO_FAST, OK)
        fr = np.nonzero(fail != 0)[0]
        reason[rows[fr]] = fail[fr]
        done = top | (fail != 0)
        if done.any():
            keep = np.nonzero(~done)[0]
            new.take(keep)
            rows, kstep = rows[keep], kstep[keep]
        tr = new
    return reason, t_top, om_t, ps_t, nu_t


def step_groups(w0, psi0, tau, psid, phis, p: TorsoParams = TorsoParams(), nu0=None,
                dtype=np.float64, chunk: int = 200_000, group_chunk: int = 100_000):
    """Step map for groups sharing a phase 1: ``phis`` (F,) step angles for every group.

    ``w0, psi0, tau, psid`` (and ``nu0``, default 0) have shape (G,).  The
    inputs must be valid (see :func:`step_map`).  Returns a TorsoStepResult
    of arrays shaped (G, F).  Phase 1 runs ``group_chunk`` groups at a time;
    phase 2 streams through a pool of ``chunk`` trajectories (memory bound).
    """
    w0 = np.asarray(w0, dtype=float).ravel()
    G = w0.size
    psi0, tau, psid, nu0 = (np.broadcast_to(np.asarray(a, dtype=float), (G,))
                            for a in (psi0, tau, psid, 0.0 if nu0 is None else nu0))
    phis = np.asarray(phis, dtype=float).ravel()
    F = phis.size
    order = np.argsort(phis, kind="stable")
    gstart = np.arange(G) * F
    res = _step_flat(w0, psi0, nu0, tau, psid, gstart, gstart + F, np.tile(0.5 * phis[order], G),
                     p, dtype, chunk, group_chunk)
    out = [np.empty((G, F), dtype=r.dtype) for r in res]
    for o, r in zip(out, res):
        o[:, order] = r.reshape(G, F)
    return TorsoStepResult(*out)


def _step_flat(w0, psi0, nu0, tau, psid, gstart, gend, targets, p, dtype,
               chunk: int = 200_000, group_chunk: int = 100_000):
    """Both phases for groups owning sorted target slices; results per input (flat)."""
    t_start = time.perf_counter()
    n_in = targets.size
    G = w0.size
    reason = np.empty(n_in, dtype=np.int8)
    t1, om_m, ps_m, nu_m = (np.empty(n_in) for _ in range(4))
    for lo in range(0, G, group_chunk):
        hi = min(G, lo + group_chunk)
        a, b = gstart[lo], gend[hi - 1]
        r = _phase1(w0[lo:hi], psi0[lo:hi], nu0[lo:hi], tau[lo:hi], psid[lo:hi],
                    gstart[lo:hi] - a, gend[lo:hi] - a, targets[a:b], p, dtype)
        for o, x in zip((reason, t1, om_m, ps_m, nu_m), r):
            o[a:b] = x
    t_mid = time.perf_counter()
    gid = np.repeat(np.arange(G), gend - gstart)
    ok = np.nonzero(reason == OK)[0]
    phi = 2.0 * targets[ok].astype(float)
    _, om_p, ps_p, nu_p = impact(0.5 * phi, om_m[ok], ps_m[ok], nu_m[ok], phi, p)
    r2, t2, w1, ps1, nu1 = _phase2(om_p, ps_p, nu_p, tau[gid[ok]], psid[gid[ok]], 0.5 * phi,
                                   p.max_step_time - t1[ok], p, dtype, pool=chunk)
    reason[ok] = r2
    nxt = [np.full(n_in, np.nan) for _ in range(4)]
    sub = r2 == OK
    good = ok[sub]
    for o, v in zip(nxt, (w1[sub], ps1[sub], nu1[sub], t1[good] + t2[sub])):
        o[good] = v
    t_end = time.perf_counter()
    PROFILE["phase1_s"] += t_mid - t_start
    PROFILE["phase2_s"] += t_end - t_mid
    PROFILE["groups"] += G
    PROFILE["phase2_trajectories"] += int(ok.size)
    return (*nxt, reason)


def stopping_landings(pitch_rate, torso_angle, torso_rate, ankle_torques, torso_targets, step_angles,
                      p: TorsoParams = TorsoParams()):
    """Post-impact states of every last step from TOP states (the stopping step of standing).

    Phase 1 of the step map from each TOP state ``(pitch_rate, torso_angle,
    torso_rate)`` (scalars, or 1-D arrays of N states, integrated together)
    for every (ankle torque, torso target) pair of the 1-D arrays, each read
    off at every step angle (ascending), then the impact.  Returns ``(ok,
    theta+, omega+, psi+, nu+)``, each shaped (torques, targets, step angles),
    with a leading N axis for array TOP states; ``ok`` is False where phase 1
    fell back or the torso fell before touchdown.
    """
    batch = np.ndim(pitch_rate) > 0
    w, ps0, nu0 = (np.atleast_1d(np.asarray(a, float)) for a in np.broadcast_arrays(
        pitch_rate, torso_angle, torso_rate))
    taus, psids = np.meshgrid(np.asarray(ankle_torques, float), np.asarray(torso_targets, float), indexing="ij")
    phis = np.sort(np.asarray(step_angles, float).ravel())
    N, K, F = w.size, taus.size, phis.size
    G = N * K
    gstart = np.arange(G) * F
    reason, _t, om_m, ps_m, nu_m = _phase1(np.repeat(w, K), np.repeat(ps0, K), np.repeat(nu0, K),
                                          np.tile(taus.ravel(), N), np.tile(psids.ravel(), N),
                                          gstart, gstart + F, np.tile(0.5 * phis, G), p, np.float64)
    ok = reason == OK
    phi = np.tile(phis, G)
    th_p, om_p, ps_p, nu_p = impact(0.5 * phi, np.where(ok, om_m, 0.0), np.where(ok, ps_m, 0.0),
                                    np.where(ok, nu_m, 0.0), phi, p)
    shape = ((N,) if batch else ()) + taus.shape + (F,)
    return tuple(np.asarray(a).reshape(shape) for a in (ok, th_p, om_p, ps_p, nu_p))


def stopping_landing(pitch_rate, torso_angle, torso_rate, ankle_torque, torso_target, step_angle,
                     p: TorsoParams = TorsoParams()):
    """Post-impact state of one given last step from each TOP state (elementwise, arrays broadcast).

    The same phase 1 and impact as :func:`stopping_landings`, one step per
    input instead of every combination.  Returns ``(ok, theta+, omega+, psi+,
    nu+)`` shaped like the broadcast inputs.
    """
    args = np.broadcast_arrays(*(np.asarray(a, float) for a in (pitch_rate, torso_angle, torso_rate,
                                                                ankle_torque, torso_target, step_angle)))
    shape = args[0].shape
    w, ps0, nu0, tau, psid, phi = (a.ravel() for a in args)
    G = w.size
    gstart = np.arange(G)
    reason, _t, om_m, ps_m, nu_m = _phase1(w, ps0, nu0, tau, psid, gstart, gstart + 1, 0.5 * phi, p, np.float64)
    ok = reason == OK
    th_p, om_p, ps_p, nu_p = impact(0.5 * phi, np.where(ok, om_m, 0.0), np.where(ok, ps_m, 0.0),
                                    np.where(ok, nu_m, 0.0), phi, p)
    return tuple(np.asarray(a).reshape(shape) for a in (ok, th_p, om_p, ps_p, nu_p))


def _valid(w0, psi0, nu0, phi, tau, psid, p):
    return (np.isfinite(w0) & np.isfinite(psi0) & np.isfinite(nu0) & np.isfinite(phi)
            & np.isfinite(tau) & np.isfinite(psid)
            & (w0 >= 0.0) & (w0 <= p.max_pitch_rate)
            & (np.abs(psi0) <= p.max_torso_angle)
            & (phi > 0.0) & (phi < p.max_step_angle)
            & (np.abs(tau) <= p.max_ankle_torque + 1e-12)
            & (np.abs(psid) <= p.max_torso_angle + 1e-12))


def step_map(pitch_rate, torso_angle, step_angle, ankle_torque, torso_target,
             p: TorsoParams = TorsoParams(), torso_rate=0.0, dtype=np.float64,
             chunk: int = 200_000) -> TorsoStepResult:
    """Vectorised TOP-to-TOP map of the walker with a torso.

    Arguments broadcast against each other.  The torso starts the step with
    rate ``torso_rate`` (default 0: at rest at TOP, the paper's assumption).
    Inputs sharing (pitch rate, torso angle, torso rate, torque, target) share
    one phase-1 integration that reads off each of their step angles.
    ``dtype=np.float32`` integrates in single precision (about 4x faster; the
    DP table builder uses it, and a test bounds its difference from float64).
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in
                                 (pitch_rate, torso_angle, torso_rate, step_angle, ankle_torque,
                                  torso_target)))
    shape = arrs[0].shape
    w0, psi0, nu0, phi, tau, psid = (a.ravel() for a in arrs)
    n = w0.size
    valid = _valid(w0, psi0, nu0, phi, tau, psid, p)
    out = [np.full(n, np.nan) for _ in range(4)]
    reason = np.full(n, INVALID, dtype=np.int8)
    iv = np.nonzero(valid)[0]
    if iv.size:
        # identical inputs are integrated once; inputs sharing everything but the
        # step angle share one phase-1 trajectory (a group)
        rows6 = np.stack([w0[iv], psi0[iv], nu0[iv], tau[iv], psid[iv], phi[iv]], axis=1)
        rows6, back = np.unique(rows6, axis=0, return_inverse=True)   # sorted: by group, then phi
        back = back.ravel()
        uniq, start = np.unique(rows6[:, :5], axis=0, return_index=True)
        bounds = np.concatenate([start, [rows6.shape[0]]])
        res = _step_flat(uniq[:, 0], uniq[:, 1], uniq[:, 2], uniq[:, 3], uniq[:, 4],
                         bounds[:-1], bounds[1:], 0.5 * rows6[:, 5], p, dtype, chunk)
        for o, r in zip(out, res[:4]):
            o[iv] = r[back]
        reason[iv] = res[4][back]
    return TorsoStepResult(*(o.reshape(shape) for o in out), reason.reshape(shape))


# --- the 1 ms simulator's hooks -------------------------------------------------

@dataclass
class TorsoHipState(HipState):
    """HipState plus the torso (angles from vertical, + forward)."""

    torso_pitch: float = 0.0       # rad
    torso_pitch_rate: float = 0.0  # rad/s
    hip_torque: float = 0.0        # N m, servo torque on the torso (+ forward)


class TorsoHooks(SimulatorHooks):
    """The walker with a torso in the 1 ms simulator core: x = psi, the third action the torso target."""

    params_type = TorsoParams
    title = "the walker with a torso"
    extra = ("psi", "nu")
    top_name = "last_top_torso"
    action_name = "torso_target"
    can_stand = True           # the 1 ms standing law on (theta, omega, psi, nu): docs/torso_model.md
    # its grid: the modal coordinates of the stance dynamics about upright (problems.torso.standing_modes)
    stand_grid = ("z_unstable", "z_stable", "z_torso_slow", "z_torso_fast")
    terrain = True
    reasons = REASONS

    def initial(self, torso_angle: float = 0.0, torso_rate: float = 0.0):
        """The torso at ``torso_angle`` (rad) and ``torso_rate`` (rad/s); the servo holds it there."""
        torso_angle = within("initial torso angle", torso_angle, self.p.max_torso_angle, "rad")
        if not math.isfinite(torso_rate):
            raise ValueError(f"initial torso rate must be finite, got {torso_rate!r}")
        return torso_angle, float(torso_rate), torso_angle

    def action(self, torso_target: float = 0.0):
        return within("torso_target", torso_target, self.p.max_torso_angle, "rad")

    def accel(self, tau, step_angle, psi_d):
        p, sin, cos = self.p, math.sin, math.cos

        def acc(y):
            th, ps, om, nu = y
            return stance_accel(sin(th), cos(th), sin(ps), cos(ps), ps, om, nu, tau, psi_d, p)
        return acc

    def touchdown(self, sim):
        """theta = phi/2 on flat ground; on terrain the planar walker's foothold guard (or a fall)."""
        return planar.foothold_touchdown(sim, self.p.leg_length)

    def impact(self, sim, y, td):
        """:func:`impact` at the touchdown pitch y[0] (phi/2 on flat ground, theta_td on terrain)."""
        th, om, ps, nu = impact(y[0], y[2], y[1], y[3], sim.step_angle, self.p)
        return (float(th), float(ps), float(om), float(nu)), planar.landing_foot(sim, y[0], self.p.leg_length)

    def fell(self, phase, y):
        return REASONS[TORSO_FELL] if abs(y[1]) >= 0.5 * math.pi else ""

    def push(self, y, impulse, lateral):
        d_omega, d_nu = push_velocity_change(y[0], y[1], impulse, self.p)
        return (y[0], y[1], y[2] + float(d_omega), y[3] + float(d_nu)), float(d_omega), 0.0

    def stand_actions(self, law, y):
        """The standing law on ``(theta, omega, psi, nu)``: (ankle torque, torso target)."""
        tau, psi_d = law(y[0], y[2], y[1], y[3])
        lim = self.p.max_torso_angle
        return tau, max(-lim, min(lim, float(psi_d)))

    def stand_limits(self):
        """Ankle torque and torso target bounds of the standing law."""
        return (self.p.max_ankle_torque, self.p.max_torso_angle)

    def hip_torque(self, sim):
        if self.p.degenerate:
            return 0.0
        return hip_torque(sim.psi, sim.nu, sim.torso_target, self.p)

    def hip_state(self, sim) -> TorsoHipState:
        base = planar.hip_state(sim.theta, sim.omega, sim.foot_x, sim.foot_z, self.p.leg_length)
        return TorsoHipState(**base.__dict__, torso_pitch=sim.psi, torso_pitch_rate=sim.nu,
                             hip_torque=self.hip_torque(sim))


HOOKS = TorsoHooks
