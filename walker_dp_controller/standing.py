"""Stopping and standing: a time-resolved DP on (stance pitch, pitch rate) at 1 ms.

The paper cannot stop: TOP events become rare and the ankle torque must act at
millisecond bandwidth (Section VI).  Following its own proposal, this module
designs a standing controller by dynamic programming on the time-resolved
state ``(theta, omega)`` with a 1 ms step, and a stopping step on the
Poincare section that lands the walker inside that controller's basin.

Standing law:
    state  theta in [-0.5, 0.5] rad, omega in [-1.5, 2.5] rad/s (201 x 201),
    action ankle torque tau in [-1, 1] N m (41 values), held for 1 ms,
    cost   dt (100 theta^2 + 10 omega^2 + tau^2) per step, discount 0.999 per
           ms (a 1 s horizon); leaving the grid is a fall (terminal cost).
Linearised, only ``|theta + omega / sqrt(g/l)| < tau_max / (m g l)`` can be
held with the ankle alone; the DP finds that band (and its nonlinear shape)
by itself.

Stopping step (at a TOP, one step of the Poincare model): the step angle and
torque whose post-impact state ``(-phi/2, omega+)`` has the lowest standing
cost-to-go; after that touchdown the standing law runs every 1 ms.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from walker_sim.models import planar
from walker_sim.standing_table import TorqueTable
from .dp.grid import Grid
from .dp.solver import SolverOptions, build_table, solve
from .policy import PolicyTable

STAND_MODEL = "planar_stand"


@dataclass(frozen=True)
class StandingSpec:
    theta_range: tuple = (-0.5, 0.5)   # rad
    omega_range: tuple = (-1.5, 2.5)   # rad/s
    n_theta: int = 201
    n_omega: int = 201
    torque_step: float = 0.05          # N m
    discount: float = 0.999            # per 1 ms step
    weights: tuple = (100.0, 10.0, 1.0)  # theta^2, omega^2, tau^2
    fail_cost: float = 1e3

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def stance_tick(theta, omega, tau, p: planar.PlanarParams = planar.PlanarParams()):
    """One RK4 step of ``p.dt`` of the stance dynamics with a held torque (vectorised)."""
    h = p.dt

    def acc(th):
        return planar.stance_acceleration(th, tau, p)

    a1 = acc(theta)
    a2 = acc(theta + 0.5 * h * omega)
    a3 = acc(theta + 0.5 * h * (omega + 0.5 * h * a1))
    a4 = acc(theta + h * (omega + 0.5 * h * a2))
    return (theta + h * omega + h * h / 6.0 * (a1 + a2 + a3),
            omega + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))


def design_standing_law(spec: StandingSpec = StandingSpec(), p: planar.PlanarParams = planar.PlanarParams()):
    """Solve the 1 ms standing DP; returns a PolicyTable with action ``ankle_torque``."""
    th = np.linspace(*spec.theta_range, spec.n_theta)
    om = np.linspace(*spec.omega_range, spec.n_omega)
    grid = Grid([th, om])
    n_tau = int(round(2 * p.max_ankle_torque / spec.torque_step))
    taus = np.linspace(-p.max_ankle_torque, p.max_ankle_torque, n_tau + 1)

    def step(states, actions):
        x, w = stance_tick(states[..., 0], states[..., 1], actions[..., 0], p)
        out = (x < th[0]) | (x > th[-1]) | (w < om[0]) | (w > om[-1])
        return np.stack([x, w], axis=-1), np.full(x.shape, p.dt), out.astype(np.int8)

    table = build_table(step, grid, ("ankle_torque",), (taus,), chunk=4096)
    X = grid.points()
    wt, ww, wu = spec.weights
    cost = p.dt * (wt * X[:, :1] ** 2 + ww * X[:, 1:2] ** 2 + wu * taus[None, :] ** 2)
    cost = np.broadcast_to(cost, table.failed.shape)
    opts = SolverOptions(discount=spec.discount, fail_cost=spec.fail_cost)
    values, policy, iters = solve(table, cost, opts)
    return PolicyTable(STAND_MODEL, 0.0, ("stance_pitch", "stance_pitch_rate"), (th, om),
                       ("ankle_torque",), {"ankle_torque": taus[policy]}, values,
                       metadata={"params": p.to_dict(), "standing": spec.to_dict(),
                                 "solver": {"method": opts.method, "iterations": int(iters)},
                                 "discount": spec.discount,
                                 "equilibrium": {"forward_speed": 0.0, "top_pitch_rate": 0.0}})


def save_standing_law(table: PolicyTable, directory) -> None:
    """Write the standing law with an index, in the policy file format."""
    from .design import save_library
    save_library([table], directory)


def load_standing_law(directory=None, p: planar.PlanarParams = planar.PlanarParams()) -> "StandingLaw":
    """The shipped (or given) standing law, verified like every policy file."""
    from .paths import default_policy_dir
    from .policy import PolicyFileError, PolicyLibrary
    lib = PolicyLibrary.load(directory or default_policy_dir(STAND_MODEL))
    table = lib.policies[0]
    if table.model != STAND_MODEL or table.action_names != ("ankle_torque",):
        raise PolicyFileError(directory or default_policy_dir(STAND_MODEL),
                              f"not a standing law (model {table.model!r})")
    return StandingLaw(table, p)


class StandingLaw(TorqueTable):
    """1 ms ankle-torque law from a standing PolicyTable (interpolated, saturated).

    The 1 ms lookup is :class:`walker_sim.standing_table.TorqueTable`'s; this
    adds the cost-to-go (:meth:`value`, :meth:`contains`) the stopping step scores with.
    """

    def __init__(self, table: PolicyTable, p: planar.PlanarParams = planar.PlanarParams()):
        th, om = table.state_axes
        super().__init__(th, om, table.actions["ankle_torque"], p.max_ankle_torque)
        self.table = table
        self.params = p
        self._grid = table.grid
        self._value = table.value.reshape(-1)
        self.fail_cost = float(table.metadata.get("standing", {}).get("fail_cost", 1e3))

    def value(self, theta, omega):
        pts = np.stack(np.broadcast_arrays(np.asarray(theta, float), np.asarray(omega, float)), axis=-1)
        return self._grid.interpolate(self._value, pts)

    def contains(self, theta, omega) -> np.ndarray:
        """True where the state is inside the grid and its cost-to-go is well below a fall."""
        th, om = self.table.state_axes
        theta, omega = np.asarray(theta, float), np.asarray(omega, float)
        inside = (theta >= th[0]) & (theta <= th[-1]) & (omega >= om[0]) & (omega <= om[-1])
        return inside & (self.value(theta, omega) < 0.1 * self.fail_cost)


def stopping_step(pitch_rate: float, law: StandingLaw, p: planar.PlanarParams = planar.PlanarParams(),
                  step_angles=np.arange(0.02, 0.99, 0.01), torques=np.linspace(-1, 1, 41)):
    """(step_angle, ankle_torque, post-impact value) of the best stopping step from a TOP.

    Phase 1 of the Poincare model with the held torque, then the impact; the
    post-impact state ``(-phi/2, omega+)`` is scored by the standing value.
    Returns None if no step lands in the standing basin (walk slower first).
    """
    phi, tau = np.meshgrid(step_angles, torques, indexing="ij")
    a = 0.5 * phi
    e1 = planar.speed_squared(pitch_rate, tau, a, p)
    # phase 1 must not stall: same test as the step map
    r = planar.step_map(pitch_rate, phi, tau, p, with_time=False)
    # phase 2 may stall or overshoot: the standing law takes over at touchdown
    ok_phase1 = (r.reason != planar.FELL_BACK) & (r.reason != planar.INVALID)
    th_p, om_p = planar.impact(a, np.sqrt(np.maximum(e1, 0.0)), phi)
    v = np.where(ok_phase1 & law.contains(th_p, om_p), law.value(th_p, om_p), np.inf)
    k = np.unravel_index(np.argmin(v), v.shape)
    if not np.isfinite(v[k]):
        return None
    return float(phi[k]), float(tau[k]), float(v[k])


@dataclass
class StopStandRun:
    """Log of a walk -> stop -> stand -> walk run (1 ms samples and TOP events)."""

    t: np.ndarray            # s, every tick
    theta: np.ndarray        # rad
    omega: np.ndarray        # rad/s
    torque: np.ndarray       # N m applied
    mode: np.ndarray         # 0 walk, 1 stopping, 2 stand
    tops: list               # (t, pitch_rate, desired) of walking TOPs
    stop_time: float         # s, TOP at which the stopping step began (nan if never)
    rest_time: float         # s, first time |theta|, |omega| < 0.02 while standing (nan if never)
    resume_time: float       # s
    fell: bool
    fall_reason: str


MODE_CODE = {"walk": 0, "stopping": 1, "stand": 2}
REST_TOL = 0.02


def run_walk_stop_stand(walk_policy, law: StandingLaw, resume_policy=None, slow_policy=None,
                        walk_for=5.0, stand_for=60.0, walk_again=10.0, record_every=1,
                        p: planar.PlanarParams = planar.PlanarParams()) -> StopStandRun:
    """Walk with ``walk_policy`` from standing, stop at the first TOP after ``walk_for`` s,
    stand for ``stand_for`` s after coming to rest, then walk with ``resume_policy``.

    If no single step reaches the standing basin, the walker first walks with
    ``slow_policy`` (the library's slowest) until one does.
    """
    from walker_sim.simulator import Simulator
    sim = Simulator(p)
    sim.set_action(*walk_policy.action(0.0))
    active = walk_policy
    log, tops = [], []
    stop_t = rest_t = resume_t = float("nan")
    end = walk_for + 10.0 + stand_for + walk_again
    n = 0
    while sim.time < end and not sim.fallen:
        for ev in sim.advance():
            if ev.kind != "top":
                continue
            if np.isnan(stop_t) and sim.time >= walk_for:
                st = stopping_step(ev.pitch_rate, law, p)
                if st is None:
                    active = slow_policy or active
                    sim.set_action(*active.action(ev.pitch_rate))
                else:
                    stop_t = sim.time
                    sim.request_stop(st[0], st[1], law)
            else:
                sim.set_action(*active.action(ev.pitch_rate))
            if sim.mode == "walk":
                tops.append((ev.time, ev.pitch_rate, active.equilibrium["top_pitch_rate"]))
        if sim.mode == "stand":
            if np.isnan(rest_t) and abs(sim.theta) < REST_TOL and abs(sim.omega) < REST_TOL:
                rest_t = sim.time
            if not np.isnan(rest_t) and sim.time >= rest_t + stand_for and resume_policy is not None:
                active = resume_policy
                resume_t = sim.time
                ev = sim.resume_walking(*active.action(max(sim.omega, 0.0)))
                tops.append((ev.time, ev.pitch_rate, active.equilibrium["top_pitch_rate"]))
                end = min(end, sim.time + walk_again)
            elif not np.isnan(rest_t) and resume_policy is None and sim.time >= rest_t + stand_for:
                break
        if sim.at_boundary:
            n += 1
            if n % record_every == 0:
                log.append((sim.time, sim.theta, sim.omega, sim.ankle_torque, MODE_CODE[sim.mode]))
    columns = [np.array(c) for c in zip(*log)] if log else [np.array([])] * 5
    return StopStandRun(*columns, tops, stop_t, rest_t, resume_t, sim.fallen, sim.fall_reason)
