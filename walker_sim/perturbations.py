"""Perturbations: pushes, terrain, model mismatch, TOP noise (pure numpy).

``Terrain`` serves the 1 ms simulators of the planar, torso and roll
walkers (their hooks' touchdown guards take a foothold above or below the
stance foot; ``docs/torso_model.md`` and ``docs/roll_model.md``, "Terrain");
the vectorised ``perturbed_step_map`` is the planar walker's.
``ModelMismatch`` and ``TopNoise`` serve all three walkers, and each
simulator applies pushes (the torso and roll models through their own
``push_velocity_change``).  The ``Perturbations`` bundle's pushes are
forward only.

Everything here is seeded and serialisable (``to_dict`` / ``from_dict``, JSON
types only), so a perturbed run can be recorded and reproduced exactly.  The
1 ms simulator (:class:`walker_sim.simulator.Simulator`) applies terrain and
pushes; the caller (the sim node, or :mod:`walker_dp_controller.analysis.robustness`)
applies the mismatch to the simulator's parameters, adds the TOP noise to
the state the controller sees, and saturates the commanded torque to the
(scaled) actuator limit.  Derivations: ``docs/planar_model.md``, section
"Terrain and pushes".

==========================  ======  ==========================================
quantity                    unit    convention
==========================  ======  ==========================================
foothold height ``h_k``     m       of foothold ``k`` relative to foothold 0
                                    (the stance foot at reset), + = up
height change ``dh``        m       ``h_{k+1} - h_k``: the step taken from TOP
                                    ``k`` lands ``dh`` above its stance foot
push impulse ``J``          N s     horizontal, on the hip mass, + = forward
push phase ``f``            1       in [0, 1): fraction of the stance angle
                                    from TOP (theta = 0) to touchdown
                                    (theta = theta_td) at which the push acts
TOP noise ``sigma``         rad/s   std of the Gaussian added to the TOP
                                    pitch rate the controller sees
scales                      1       sim value / nominal value, > 0
==========================  ======  ==========================================

The planar walker on uneven ground (massless legs, the swing leg placed at
the commanded inter-leg angle ``phi`` from the TOP on, as in the DP model):

* touchdown guard: the swing foot height ``l cos(theta) - l cos(phi - theta)``
  equals ``dh``, i.e. ``theta_td = phi/2 - asin(dh / (2 l sin(phi/2)))``;
* reachable footholds: during phase 1 (0 <= theta <= phi) the swing foot
  descends monotonically from ``+c`` to ``-c`` with the clearance
  ``c = l (1 - cos(phi))``.  A foothold with ``dh >= c`` is above the swing
  foot already at TOP: the walker **trips**; one with ``dh <= -c`` is never
  reached: it **misses the foothold** (falls forward);
* impact: unchanged, ``omega+ = omega- cos(phi)`` and ``theta+ = theta_td - phi``
  (the point mass keeps its angular momentum about the new foot; the step
  height only moves where the impact happens);
* push: ``delta omega = J cos(theta) / (m l)`` (the impulse's moment
  ``l cos(theta) J`` about the stance foot changes the angular momentum
  ``m l^2 omega``; the component along the leg is taken by the ground).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .models import planar
from .models.planar import (MISSED_FOOTHOLD, TRIPPED, PlanarParams, clearance,  # noqa: F401 (re-exported)
                            touchdown_angle, touchdown_angle_scalar)
from .simulator import Simulator, check_push  # noqa: F401  (check_push re-exported)

# Failure reasons beyond planar.REASONS (the planar codes 0..4 keep their meaning): the
# planar model's terrain reasons, TRIPPED and MISSED_FOOTHOLD.
REASONS = planar.TERRAIN_REASONS

_CHUNK = 256                     # draws per seeded block (random access by step index)
_TERRAIN_STREAM, _NOISE_STREAM = 1, 2


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _block(seed: int, stream: int, index: int, kind: str) -> np.ndarray:
    rng = np.random.default_rng([seed, stream, index])
    return rng.uniform(-1.0, 1.0, _CHUNK) if kind == "uniform" else rng.standard_normal(_CHUNK)


# --- terrain ------------------------------------------------------------------

class Terrain:
    """Height of each successive foothold (m) relative to the first one.

    Build with :meth:`flat`, :meth:`profile` or :meth:`random`.  Foothold 0 is
    the stance foot at reset; the step taken from TOP ``k`` lands on foothold
    ``k + 1``.  ``height(k)`` is deterministic and random-access.
    """

    KINDS = ("flat", "profile", "random")
    PROFILE_MODES = ("hold", "repeat")
    RANDOM_MODES = ("steps", "heights")

    def __init__(self, kind: str = "flat", heights=(), mode: str = "hold", amplitude: float = 0.0,
                 seed: int = 0):
        if kind not in self.KINDS:
            raise ValueError(f"terrain kind {kind!r} is not one of {', '.join(self.KINDS)}")
        self.kind = kind
        self.heights = tuple(float(h) for h in heights)
        self.mode = mode
        self.amplitude = float(amplitude)
        self.seed = _check_seed(seed)
        if kind == "profile":
            if not self.heights or not all(math.isfinite(h) for h in self.heights):
                raise ValueError("a terrain profile needs at least one finite height (m)")
            if mode not in self.PROFILE_MODES:
                raise ValueError(f"profile mode {mode!r} is not one of {', '.join(self.PROFILE_MODES)}")
        if kind == "random":
            if not (math.isfinite(self.amplitude) and self.amplitude >= 0.0):
                raise ValueError(f"terrain amplitude must be finite and >= 0 m, got {amplitude!r}")
            if mode not in self.RANDOM_MODES:
                raise ValueError(f"random terrain mode {mode!r} is not one of {', '.join(self.RANDOM_MODES)}")
        self._cum = np.zeros(1)  # random 'steps': cumulative heights h_0..h_n

    @classmethod
    def flat(cls) -> "Terrain":
        return cls("flat")

    @classmethod
    def profile(cls, heights, mode: str = "hold") -> "Terrain":
        """Footholds 1, 2, ... at ``heights`` (m); after the list, ``hold`` the last or ``repeat`` it."""
        return cls("profile", heights=heights, mode=mode)

    @classmethod
    def random(cls, amplitude: float, seed: int = 0, mode: str = "steps") -> "Terrain":
        """Seeded random terrain of amplitude ``amplitude`` (m).

        ``steps`` (default): each step's height change ``h_{k+1} - h_k`` is
        i.i.d. uniform in [-a, a] (the ground wanders; the walker feels at
        most ``a`` per step).  ``heights``: each foothold's height is i.i.d.
        uniform in [-a, a] (bounded ground; changes up to ``2 a``).  The
        draws do not depend on ``a``, so a larger amplitude scales the same
        ground.
        """
        return cls("random", amplitude=amplitude, seed=seed, mode=mode)

    @property
    def is_flat(self) -> bool:
        return (self.kind == "flat" or (self.kind == "random" and self.amplitude == 0.0)
                or (self.kind == "profile" and all(h == 0.0 for h in self.heights)))

    def _uniform(self, k: int) -> float:
        return float(_block(self.seed, _TERRAIN_STREAM, k // _CHUNK, "uniform")[k % _CHUNK])

    def height(self, step_index: int) -> float:
        """Height (m) of foothold ``step_index`` (>= 0) relative to foothold 0."""
        k = int(step_index)
        if k < 0:
            raise ValueError(f"foothold index must be >= 0, got {step_index!r}")
        if k == 0 or self.kind == "flat":
            return 0.0
        if self.kind == "profile":
            n = len(self.heights)
            return self.heights[min(k, n) - 1] if self.mode == "hold" else self.heights[(k - 1) % n]
        if self.mode == "heights":
            return self.amplitude * self._uniform(k - 1)
        while self._cum.size <= k:
            b = (self._cum.size - 1) // _CHUNK
            draws = _block(self.seed, _TERRAIN_STREAM, b, "uniform")
            self._cum = np.concatenate([self._cum, self._cum[-1] + np.cumsum(draws)])
        return float(self.amplitude * self._cum[k])

    def height_change(self, step_index: int) -> float:
        """``h_{k+1} - h_k`` (m): the rise met by the step taken from TOP ``k``."""
        return self.height(step_index + 1) - self.height(step_index)

    def height_changes(self, n_steps: int) -> np.ndarray:
        """Height changes of steps 0 .. n_steps-1 (m), as an array."""
        h = np.array([self.height(k) for k in range(n_steps + 1)])
        return np.diff(h)

    def to_dict(self) -> dict:
        if self.kind == "flat":
            return {"kind": "flat"}
        if self.kind == "profile":
            return {"kind": "profile", "heights": list(self.heights), "mode": self.mode}
        return {"kind": "random", "amplitude": self.amplitude, "seed": self.seed, "mode": self.mode}

    @classmethod
    def from_dict(cls, d: dict) -> "Terrain":
        d = dict(d)
        kind = d.pop("kind", "flat")
        unknown = set(d) - {"heights", "mode", "amplitude", "seed"}
        if unknown:
            raise ValueError(f"unknown terrain keys: {', '.join(sorted(unknown))}")
        return cls(kind, **d)

    def __eq__(self, other):
        return isinstance(other, Terrain) and self.to_dict() == other.to_dict()

    def __repr__(self):
        return f"Terrain({self.to_dict()})"


# --- sensor noise -------------------------------------------------------------

class TopNoise:
    """Gaussian noise (rad/s) on the TOP pitch rate the controller sees.

    ``sample(k)`` is deterministic in (seed, k): the noise of TOP ``k`` (the
    simulator's ``Event.step``) does not depend on how many were drawn before.
    """

    def __init__(self, sigma: float = 0.0, seed: int = 0):
        if not (math.isfinite(sigma) and sigma >= 0.0):
            raise ValueError(f"TOP noise sigma must be finite and >= 0 rad/s, got {sigma!r}")
        self.sigma = float(sigma)
        self.seed = _check_seed(seed)
        self._blocks: dict = {}

    def _z(self, k: int) -> float:
        b = k // _CHUNK
        if b not in self._blocks:
            if len(self._blocks) > 64:
                self._blocks.clear()
            self._blocks[b] = _block(self.seed, _NOISE_STREAM, b, "normal")
        return float(self._blocks[b][k % _CHUNK])

    def sample(self, step_index: int) -> float:
        """Noise (rad/s) added at TOP ``step_index`` (>= 0)."""
        k = int(step_index)
        if k < 0:
            raise ValueError(f"TOP index must be >= 0, got {step_index!r}")
        return 0.0 if self.sigma == 0.0 else self.sigma * self._z(k)

    def samples(self, n_steps: int) -> np.ndarray:
        return np.array([self.sample(k) for k in range(n_steps)])

    def observe(self, step_index: int, pitch_rate: float, lo: float = 0.0, hi: float = math.inf) -> float:
        """The pitch rate the controller sees: true + noise, clipped to [lo, hi] rad/s."""
        return float(min(max(pitch_rate + self.sample(step_index), lo), hi))

    def to_dict(self) -> dict:
        return {"sigma": self.sigma, "seed": self.seed}

    @classmethod
    def from_dict(cls, d: dict) -> "TopNoise":
        return cls(float(d.get("sigma", 0.0)), int(d.get("seed", 0)))

    def __eq__(self, other):
        return isinstance(other, TopNoise) and self.to_dict() == other.to_dict()

    def __repr__(self):
        return f"TopNoise({self.sigma}, seed={self.seed})"


# --- model mismatch -----------------------------------------------------------

@dataclass(frozen=True)
class ModelMismatch:
    """Scales applied to the simulated walker; the controller keeps its nominal tables."""

    mass_scale: float = 1.0
    leg_length_scale: float = 1.0
    torque_limit_scale: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{f.name} must be a finite number > 0, got {v!r}")

    @property
    def is_nominal(self) -> bool:
        return self.mass_scale == self.leg_length_scale == self.torque_limit_scale == 1.0

    def apply(self, params):
        """The simulated walker's parameters: masses, leg length and ankle-torque limit scaled.

        Takes the parameters of any of the three walkers: ``PlanarParams`` and
        ``RollParams`` (``mass``), ``TorsoParams`` (``hip_mass`` and
        ``torso_mass`` both scaled, so their ratio and the torso length stay
        nominal).
        """
        if not dataclasses.is_dataclass(params) or not hasattr(params, "max_ankle_torque"):
            raise TypeError(f"ModelMismatch applies to walker parameters, got {type(params).__name__}")
        masses = [n for n in ("mass", "hip_mass", "torso_mass") if hasattr(params, n)]
        return dataclasses.replace(params, **{n: getattr(params, n) * self.mass_scale for n in masses},
                                   leg_length=params.leg_length * self.leg_length_scale,
                                   max_ankle_torque=params.max_ankle_torque * self.torque_limit_scale)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "ModelMismatch":
        return cls(**{k: float(v) for k, v in d.items()})


def saturate_action(step_angle: float, ankle_torque: float, params: PlanarParams) -> tuple:
    """The action the simulated actuators produce: the torque clipped to ``params.max_ankle_torque``.

    Under a torque-limit mismatch the controller still commands its nominal
    range; the simulated ankle saturates instead of refusing the command.
    """
    t = params.max_ankle_torque
    return float(step_angle), float(min(max(ankle_torque, -t), t))


# --- pushes and the bundle ----------------------------------------------------

@dataclass(frozen=True)
class Push:
    """A horizontal impulse ``impulse`` (N s, + forward) on the hip at a time or a phase."""

    impulse: float
    at_time: float | None = None   # s of sim time
    at_phase: float | None = None  # [0, 1) of the way from TOP to touchdown (stance angle)

    def __post_init__(self):
        check_push(self.impulse, self.at_time, self.at_phase)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class Perturbations:
    """Everything that perturbs one run, seeded, with a JSON form for the bag.

    ``seed`` is the run's seed; :meth:`from_seed` derives the terrain and
    noise streams from it (they use independent streams of the same seed).
    """

    seed: int = 0
    terrain: Terrain = field(default_factory=Terrain.flat)
    noise: TopNoise = field(default_factory=TopNoise)
    mismatch: ModelMismatch = field(default_factory=ModelMismatch)
    pushes: tuple = ()

    def __post_init__(self):
        self.seed = _check_seed(self.seed)
        self.pushes = tuple(p if isinstance(p, Push) else Push(**p) for p in self.pushes)

    @classmethod
    def from_seed(cls, seed: int, terrain_amplitude: float = 0.0, noise_sigma: float = 0.0,
                  mismatch: ModelMismatch | None = None, pushes=(), terrain_mode: str = "steps"):
        terrain = Terrain.random(terrain_amplitude, seed, terrain_mode) if terrain_amplitude > 0 else Terrain.flat()
        return cls(seed, terrain, TopNoise(noise_sigma, seed), mismatch or ModelMismatch(), tuple(pushes))

    @property
    def is_nominal(self) -> bool:
        return (self.terrain.is_flat and self.noise.sigma == 0.0 and self.mismatch.is_nominal
                and not self.pushes)

    def sim_params(self, nominal: PlanarParams = PlanarParams()) -> PlanarParams:
        return self.mismatch.apply(nominal)

    def make_simulator(self, nominal: PlanarParams = PlanarParams(), initial_pitch_rate: float = 0.0):
        """A :class:`~walker_sim.simulator.Simulator` with the mismatch, terrain and pushes applied."""
        sim = Simulator(self.sim_params(nominal), initial_pitch_rate,
                        terrain=None if self.terrain.is_flat else self.terrain)
        for p in self.pushes:
            sim.schedule_push(p.impulse, at_time=p.at_time, at_phase=p.at_phase)
        return sim

    def observe(self, step_index: int, pitch_rate: float, hi: float = math.inf) -> float:
        return self.noise.observe(step_index, pitch_rate, 0.0, hi)

    def to_dict(self) -> dict:
        return {"seed": self.seed, "terrain": self.terrain.to_dict(), "noise": self.noise.to_dict(),
                "mismatch": self.mismatch.to_dict(), "pushes": [p.to_dict() for p in self.pushes]}

    @classmethod
    def from_dict(cls, d: dict) -> "Perturbations":
        unknown = set(d) - {"seed", "terrain", "noise", "mismatch", "pushes"}
        if unknown:
            raise ValueError(f"unknown perturbation keys: {', '.join(sorted(unknown))}")
        return cls(int(d.get("seed", 0)), Terrain.from_dict(d.get("terrain", {"kind": "flat"})),
                   TopNoise.from_dict(d.get("noise", {})), ModelMismatch.from_dict(d.get("mismatch", {})),
                   tuple(Push(**p) for p in d.get("pushes", ())))


# --- the perturbed step map (the terrain geometry is the planar model's) --------

class PerturbedStep(NamedTuple):
    next_pitch_rate: np.ndarray  # rad/s at the next TOP (nan where failed)
    reason: np.ndarray           # int8, codes of :data:`REASONS`
    touchdown_angle: np.ndarray  # rad, stance angle at touchdown (nan where unreachable)
    step_time: np.ndarray = None # s from TOP to TOP (nan where failed or pushed; None: not asked for)

    fell = planar.StepResult.fell


def perturbed_step_map(pitch_rate, step_angle, ankle_torque, params: PlanarParams = PlanarParams(),
                       height_change=0.0, push=0.0, push_phase=0.5, mass=None, leg_length=None,
                       max_ankle_torque=None, with_time: bool = False) -> PerturbedStep:
    """Vectorised TOP-to-TOP map with a foothold height change, a push and scaled parameters.

    All array arguments broadcast.  ``mass``, ``leg_length`` and
    ``max_ankle_torque`` default to ``params`` (give arrays to scan a
    mismatch).  The commanded torque is saturated to ``max_ankle_torque``
    (the simulated actuator).  ``push`` (N s) acts at the stance angle
    ``push_phase * theta_td`` of phase 1.  With no height change, no push and
    nominal parameters it equals :func:`walker_sim.models.planar.step_map`.

    ``with_time``: also the step time (s), the planar model's phase-time
    integral over phase 1 (0 -> theta_td) and phase 2 (theta_td - phi -> 0),
    the TOP taken on the new stance foot's own level; bit-identical to
    ``step_map``'s on flat ground.  A pushed step's time is not computed
    (nan; use the 1 ms simulator).
    """
    p = params
    m = np.asarray(p.mass if mass is None else mass, dtype=float)
    l = np.asarray(p.leg_length if leg_length is None else leg_length, dtype=float)
    tmax = np.asarray(p.max_ankle_torque if max_ankle_torque is None else max_ankle_torque, dtype=float)
    w0, phi, tau, dh, J, f, m, l, tmax = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (pitch_rate, step_angle, ankle_torque, height_change,
                                                push, push_phase, m, l, tmax)))
    reason = np.zeros(w0.shape, dtype=np.int8)
    valid = (np.isfinite(w0) & np.isfinite(phi) & np.isfinite(tau) & np.isfinite(dh) & np.isfinite(J)
             & (w0 >= 0.0) & (w0 <= p.max_pitch_rate) & (phi > 0.0) & (phi < p.max_step_angle)
             & (f >= 0.0) & (f < 1.0) & (m > 0.0) & (l > 0.0) & (tmax >= 0.0))
    reason[~valid] = planar.INVALID
    w0 = np.where(valid, w0, 0.5)
    phi = np.where(valid, phi, 0.5)
    tau = np.clip(np.where(valid, tau, 0.0), -tmax, tmax)
    dh = np.where(valid, dh, 0.0)
    J = np.where(valid, J, 0.0)
    # the planar model's energy integral, with the (possibly scaled, per-element) mass and length
    pa = dataclasses.replace(p, mass=m, leg_length=l)

    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        c = clearance(phi, l)
        reason[valid & (dh >= c)] = TRIPPED
        reason[valid & (dh <= -c)] = MISSED_FOOTHOLD
        reach = reason == planar.OK
        th_td = np.where(reach, touchdown_angle(phi, dh, l), 0.5 * phi)

        def e(wa2, a, th):  # omega^2 at th, starting from omega^2 = wa2 at a
            return wa2 + planar.speed_squared(0.0, tau, th, pa) - planar.speed_squared(0.0, tau, a, pa)

        def emin(wa2, lo, hi):  # min of omega^2 over [lo, hi], omega^2 = wa2 at lo
            return wa2 - planar.speed_squared(0.0, tau, lo, pa) + planar._min_speed_squared(0.0, tau, lo, hi, pa)

        def stalls(wa, lo, hi):  # omega reaches 0 on [lo, hi] starting with omega = wa >= 0 at lo
            acc = m * p.gravity * l * np.sin(lo) + tau
            return np.where(wa == 0.0, acc <= 0.0, emin(wa * wa, lo, hi) <= 0.0) | (wa < 0.0)

        # phase 1: 0 -> theta_p (push) -> theta_td
        th_p = np.where(J == 0.0, 0.0, f * th_td)
        fell_a = stalls(w0, 0.0, th_p) & (th_p > 0.0)
        w_p = np.sqrt(np.maximum(e(w0 * w0, 0.0, th_p), 0.0))
        w_p = np.where(th_p == 0.0, w0, w_p) + J * np.cos(th_p) / (m * l)
        fell_b = stalls(w_p, th_p, th_td)
        fell1 = (reason == planar.OK) & (fell_a | fell_b)
        reason[fell1] = planar.FELL_BACK
        w_minus = np.sqrt(np.maximum(e(w_p * w_p, th_p, th_td), 0.0))
        # impact and phase 2: theta+ = theta_td - phi -> 0
        th_plus, w_plus = planar.impact(th_td, w_minus, phi)
        w2_sq = e(w_plus * w_plus, th_plus, 0.0)
        fell2 = (reason == planar.OK) & (stalls(w_plus, th_plus, 0.0) | (w2_sq <= 0.0))
        reason[fell2] = planar.NO_TOP
        w2 = np.sqrt(np.maximum(w2_sq, 0.0))
        reason[(reason == planar.OK) & (w2 > p.max_pitch_rate)] = planar.TOO_FAST
        ok = reason == planar.OK
        step_time = None
        if with_time:   # the model's quadrature, its params per element (the last axis: the nodes)
            pt = dataclasses.replace(p, mass=m[..., None], leg_length=l[..., None])
            t = planar._phase_time(w0, tau, th_td, pt) + planar._phase_time(w2, tau, th_plus, pt)
            step_time = np.where(ok & (J == 0.0), t, np.nan)
    return PerturbedStep(np.where(ok, w2, np.nan), reason,
                         np.where(valid & (reason != TRIPPED) & (reason != MISSED_FOOTHOLD), th_td, np.nan),
                         step_time)
