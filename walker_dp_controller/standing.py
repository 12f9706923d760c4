"""Stopping and standing: a time-resolved DP at 1 ms, one design for every walker that stands.

The paper cannot stop: TOP events become rare and the ankle torque must act at
millisecond bandwidth (Section VI).  Following its own proposal, this module
designs a standing controller by dynamic programming on the walker's
time-resolved state with a 1 ms step, and a stopping step on the Poincare
section that lands the walker inside that controller's basin.

What differs between walkers is a *standing spec* (the standing hooks of the
walker): its time-resolved state and actions, the grid (over the state itself
or over fixed linear coordinates ``z = T x`` of it), the 1 ms tick, the cost
and the candidate stopping steps from a TOP.  :class:`StandingSpec` here is
the planar walker's; the walker with a torso's is
:class:`walker_dp_controller.problems.torso.TorsoStandingSpec`
(``docs/torso_model.md``, "Stopping and standing").  The design
(:func:`design_standing_law`), the law (:class:`StandingLaw`, the simulator's
:class:`walker_sim.standing_table.StandTable` plus the cost-to-go), the
stopping step (:func:`stopping_step`) and the offline walk -> stop -> stand ->
walk run (:func:`run_walk_stop_stand`) are one implementation for all.

Planar standing law:
    state  theta in [-0.5, 0.5] rad, omega in [-1.5, 2.5] rad/s (201 x 201),
    action ankle torque tau in [-1, 1] N m (41 values), held for 1 ms,
    cost   dt (100 theta^2 + 10 omega^2 + tau^2) per step, discount 0.999 per
           ms (a 1 s horizon); leaving the grid is a fall (terminal cost).
Linearised, only ``|theta + omega / sqrt(g/l)| < tau_max / (m g l)`` can be
held with the ankle alone; the DP finds that band (and its nonlinear shape)
by itself.

Stopping step (at a TOP, one step of the Poincare model): the step angle and
torque (and the walker's third action) whose post-impact state has the
lowest standing cost-to-go; after that touchdown the standing law runs every
1 ms.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from walker_sim.models import planar
from walker_sim.standing_table import StandTable
from .dp.grid import Grid
from .dp.solver import SolverOptions, _masked_cost, build_table, improved, q_values, solve
from .policy import PolicyTable
from .problems import module_of, standing_bodies

STAND_MODEL = "planar_stand"

def spec_class(body: str) -> type:
    """The standing spec class of a simulated body (its problem module's ``standing_spec()``);
    ValueError if it cannot stand.  The spec's policy model is ``<body>_stand``."""
    if body not in standing_bodies():
        raise ValueError(f"no standing law for model {body!r}; the walkers that stand: "
                         f"{', '.join(standing_bodies())}")
    return module_of(body).standing_spec()


def _spec_from_metadata(meta: dict):
    body = str(meta.get("model", "")).removesuffix("_stand")
    cls = spec_class(body)
    fields = {k: tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
              for k, v in meta.get("standing", {}).items() if k in cls.__dataclass_fields__}
    return cls(**fields)


def rk4_tick(acc, x, h):
    """One RK4 step of ``h`` of ``q'' = acc(q, q')`` on state arrays ``x = (q..., q'...)`` (vectorised).

    ``x`` is a tuple of the coordinates then their rates; ``acc(q, qd)`` returns
    the accelerations as a tuple.
    """
    n = len(x) // 2
    q, v = x[:n], x[n:]
    a1 = acc(q, v)
    q2 = tuple(qi + 0.5 * h * vi for qi, vi in zip(q, v))
    v2 = tuple(vi + 0.5 * h * ai for vi, ai in zip(v, a1))
    a2 = acc(q2, v2)
    q3 = tuple(qi + 0.5 * h * vi for qi, vi in zip(q, v2))
    v3 = tuple(vi + 0.5 * h * ai for vi, ai in zip(v, a2))
    a3 = acc(q3, v3)
    q4 = tuple(qi + h * vi for qi, vi in zip(q, v3))
    v4 = tuple(vi + h * ai for vi, ai in zip(v, a3))
    a4 = acc(q4, v4)
    h6 = h / 6.0
    return (tuple(qi + h6 * (vi + 2.0 * (b + c) + d) for qi, vi, b, c, d in zip(q, v, v2, v3, v4))
            + tuple(vi + h6 * (ai + 2.0 * (b + c) + d) for vi, ai, b, c, d in zip(v, a1, a2, a3, a4)))


@dataclass(frozen=True)
class StandingSpec:
    """The planar walker's standing DP: state (theta, omega), action the ankle torque."""

    theta_range: tuple = (-0.5, 0.5)   # rad
    omega_range: tuple = (-1.5, 2.5)   # rad/s
    n_theta: int = 201
    n_omega: int = 201
    torque_step: float = 0.05          # N m
    discount: float = 0.999            # per 1 ms step
    weights: tuple = (100.0, 10.0, 1.0)  # theta^2, omega^2, tau^2
    fail_cost: float = 1e3

    body = "planar"
    model = STAND_MODEL
    #: the time-resolved state the law is called on (the simulator hooks' ``stand_actions`` order)
    state_names = ("stance_pitch", "stance_pitch_rate")
    grid_names = state_names           # the grid is on the state itself
    action_names = ("ankle_torque",)
    evaluation = "direct"              # policy evaluation by a sparse LU (40 401 states)
    top_names = ("pitch_rate",)        # what the stopping step starts from
    stop_action_names = ("step_angle", "ankle_torque")
    stop_table_rate_step = 0.01        # rad/s, the stopping table's TOP grid

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @staticmethod
    def params_type():
        return planar.PlanarParams()

    def grid_axes(self, p) -> list:
        return [np.linspace(*self.theta_range, self.n_theta), np.linspace(*self.omega_range, self.n_omega)]

    def transform(self, p):
        return None

    def action_axes(self, p) -> tuple:
        n_tau = int(round(2 * p.max_ankle_torque / self.torque_step))
        return (np.linspace(-p.max_ankle_torque, p.max_ankle_torque, n_tau + 1),)

    def limits(self, p) -> tuple:
        return (p.max_ankle_torque,)

    def tick(self, x, u, p) -> tuple:
        return stance_tick(x[0], x[1], u[0], p)

    def cost(self, x, u, p):
        wt, ww, wu = self.weights
        return p.dt * (wt * x[0] ** 2 + ww * x[1] ** 2 + wu * u[0] ** 2)

    def top_state(self, sim) -> tuple:
        """What the stopping step starts from: the TOP pitch rate."""
        return (sim.last_top_rate,)

    def landings(self, top, p, step_angles=np.arange(0.02, 0.99, 0.01), torques=np.linspace(-1, 1, 41)):
        """Candidate stopping steps from TOP state ``top`` = (pitch_rate,), or N of them, shape (N, 1).

        Returns (actions (M, 2): step angle, torque; post-impact states (M, 2),
        (N, M, 2) for N TOP states; ok (M,) or (N, M)).
        Phase 1 of the Poincare model with the held torque must not stall;
        phase 2 may stall or overshoot: the standing law takes over at touchdown.
        """
        top = np.asarray(top, float)
        pitch_rate = np.atleast_2d(top)[:, :1, None]          # (N, 1, 1)
        phi, tau = np.meshgrid(step_angles, torques, indexing="ij")
        a = 0.5 * phi
        e1 = planar.speed_squared(pitch_rate, tau, a, p)
        r = planar.step_map(pitch_rate, phi, tau, p, with_time=False)
        ok = (r.reason != planar.FELL_BACK) & (r.reason != planar.INVALID)
        th_p, om_p = planar.impact(a, np.sqrt(np.maximum(e1, 0.0)), phi)
        n = pitch_rate.shape[0]
        states = np.stack([np.broadcast_to(th_p, e1.shape).reshape(n, -1), om_p.reshape(n, -1)], axis=-1)
        ok = np.broadcast_to(ok, e1.shape).reshape(n, -1)
        if top.ndim < 2:
            states, ok = states[0], ok[0]
        return np.stack([phi.ravel(), tau.ravel()], axis=1), states, ok

    def land(self, tops, actions, p):
        """Post-impact states (N, 2) and ok (N,) of the given stopping steps (N, 2) from TOP states (N, 1)."""
        w, phi, tau = np.atleast_2d(tops)[:, 0], np.atleast_2d(actions)[:, 0], np.atleast_2d(actions)[:, 1]
        e1 = planar.speed_squared(w, tau, 0.5 * phi, p)
        r = planar.step_map(w, phi, tau, p, with_time=False)
        ok = (r.reason != planar.FELL_BACK) & (r.reason != planar.INVALID)
        th_p, om_p = planar.impact(0.5 * phi, np.sqrt(np.maximum(e1, 0.0)), phi)
        return np.stack(np.broadcast_arrays(th_p, om_p), axis=-1), ok

    def stopping_axes(self, p) -> list:
        """The TOP-state grid of the stopping table: the pitch rate over [0, 3] rad/s."""
        return [np.round(np.arange(0.0, p.max_pitch_rate + 1e-9, self.stop_table_rate_step), 10)]


def stance_tick(theta, omega, tau, p: planar.PlanarParams = planar.PlanarParams()):
    """One RK4 step of ``p.dt`` of the planar stance dynamics with a held torque (vectorised)."""
    h = p.dt

    def acc(th):
        return planar.stance_acceleration(th, tau, p)

    a1 = acc(theta)
    a2 = acc(theta + 0.5 * h * omega)
    a3 = acc(theta + 0.5 * h * (omega + 0.5 * h * a1))
    a4 = acc(theta + h * (omega + 0.5 * h * a2))
    return (theta + h * omega + h * h / 6.0 * (a1 + a2 + a3),
            omega + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))


def _policy_iteration_krylov(table, cost, options: SolverOptions, rtol: float = 1e-9):
    """Howard policy iteration with each policy evaluated by BiCGSTAB from the last values.

    The same Bellman equation as :func:`walker_dp_controller.dp.solver.policy_iteration`;
    a sparse LU of a 4-D grid's (I - gamma P) fills in far beyond memory, the
    Krylov solve does not.  Returns (V, policy, iterations).
    """
    cost = _masked_cost(table, cost)
    S = table.n_states
    rows = np.arange(S)
    eye = sp.identity(S, format="csr")

    def evaluate(policy, v0):
        idx, w = table.index[rows, policy], table.weight[rows, policy]
        c = np.where(table.failed[rows, policy], options.fail_cost, cost[rows, policy])
        P = sp.csr_matrix((w.ravel(), (np.repeat(rows, idx.shape[1]), idx.ravel())), shape=(S, S))
        v, info = spla.bicgstab(eye - options.discount * P, c, x0=v0, rtol=rtol, atol=0.0, maxiter=20000)
        if info != 0:
            raise RuntimeError(f"standing DP: policy evaluation did not converge (BiCGSTAB info {info})")
        return v

    policy = np.argmin(np.where(table.failed, options.fail_cost, cost), axis=1)
    values = evaluate(policy, None)
    for k in range(1, options.max_iter + 1):
        new = improved(q_values(table, cost, values, options), policy)
        if new is None:
            break
        policy = new
        values = evaluate(policy, values)
    return values, policy, k


def design_standing_law(spec=StandingSpec(), p=None) -> PolicyTable:
    """Solve the 1 ms standing DP of ``spec``'s walker; returns a PolicyTable of its actions."""
    p = spec.params_type() if p is None else p
    axes = spec.grid_axes(p)
    grid = Grid(axes)
    T = spec.transform(p)
    Tinv = None if T is None else np.linalg.inv(T)
    d = len(axes)

    def to_x(z):
        x = z if T is None else z @ Tinv.T
        return tuple(x[..., i] for i in range(d))

    def step(states, actions):
        x = to_x(states)
        u = tuple(actions[..., i] for i in range(actions.shape[-1]))
        y = np.stack(spec.tick(x, u, p), axis=-1)
        z = y if T is None else y @ T.T
        out = np.zeros(z.shape[:-1], dtype=bool)
        for i, a in enumerate(axes):
            out |= (z[..., i] < a[0]) | (z[..., i] > a[-1])
        return z, np.full(out.shape, p.dt), out.astype(np.int8)

    table = build_table(step, grid, spec.action_names, spec.action_axes(p), chunk=4096)
    x = to_x(grid.points())
    u = tuple(table.actions[:, i] for i in range(table.actions.shape[1]))
    cost = spec.cost(tuple(c[:, None] for c in x), tuple(c[None, :] for c in u), p)
    cost = np.broadcast_to(cost, table.failed.shape)
    opts = SolverOptions(discount=spec.discount, fail_cost=spec.fail_cost)
    if spec.evaluation == "direct":
        values, policy, iters = solve(table, cost, opts)
        method = opts.method
    else:
        values, policy, iters = _policy_iteration_krylov(table, cost, opts)
        method = "policy_iteration (BiCGSTAB evaluation)"
    meta = {"params": p.to_dict(), "standing": spec.to_dict(),
            "solver": {"method": method, "iterations": int(iters)},
            "discount": spec.discount,
            "equilibrium": {"forward_speed": 0.0, "top_pitch_rate": 0.0}}
    if T is not None:
        meta["transform"] = {"state": list(spec.state_names), "matrix": np.asarray(T).tolist()}
    return PolicyTable(spec.model, 0.0, spec.grid_names, axes, spec.action_names,
                       {n: table.actions[policy, i] for i, n in enumerate(spec.action_names)}, values,
                       metadata=meta)


def save_standing_law(table: PolicyTable, directory) -> None:
    """Write the standing law with an index, in the policy file format."""
    from .design import save_library
    save_library([table], directory)


def load_standing_law(directory=None, p=None, body: str = "planar") -> "StandingLaw":
    """The shipped standing law of ``body`` (or the one in ``directory``), verified like every policy file."""
    from .paths import default_policy_dir
    from .policy import PolicyFileError, PolicyLibrary
    spec_class(body)
    where = directory or default_policy_dir(f"{body}_stand")
    lib = PolicyLibrary.load(where)
    table = lib.policies[0]
    cls = spec_class(body)
    if table.model != cls.model or table.action_names != cls.action_names:
        raise PolicyFileError(where, f"not a standing law of model {body!r} (model {table.model!r}, "
                                     f"actions {list(table.action_names)})")
    law = StandingLaw(table, p)
    law.stopping = load_stopping_table(law, where)
    return law


class StandingLaw(StandTable):
    """The 1 ms standing law from a standing PolicyTable (interpolated, saturated).

    The 1 ms lookup is :class:`walker_sim.standing_table.StandTable`'s (the
    planar law returns the torque as a float, the torso's a tuple); this adds
    the spec, the cost-to-go (:meth:`value`, :meth:`contains`) that the
    stopping step scores with.
    """

    def __init__(self, table: PolicyTable, p=None):
        self.spec = _spec_from_metadata(table.metadata)
        self.params = self.spec.params_type() if p is None else p
        tr = table.metadata.get("transform")
        T = None if tr is None else np.asarray(tr["matrix"], float)
        super().__init__(table.state_axes, [table.actions[n] for n in self.spec.action_names],
                         self.spec.limits(self.params), T)
        self.table = table
        self._grid = table.grid
        self._value = table.value.reshape(-1)
        self.fail_cost = float(table.metadata.get("standing", {}).get("fail_cost", 1e3))
        self.stopping = None         # the stopping table (load_stopping_table); None: the search

    def __call__(self, *x):
        out = super().__call__(*x)
        return out[0] if len(out) == 1 else out

    def _z(self, x):
        pts = np.stack(np.broadcast_arrays(*(np.asarray(c, float) for c in x)), axis=-1)
        return pts if self.transform is None else pts @ self.transform.T

    def value(self, *x):
        """Cost-to-go at the time-resolved state(s) ``x`` (arrays broadcast)."""
        return self._grid.interpolate(self._value, self._z(x))

    def score(self, states, basin: bool = True) -> np.ndarray:
        """Cost-to-go of time-resolved states (shape (..., d), in ``state_names`` order); inf outside
        the basin (outside the grid or within a tenth of a fall; ``basin=False``: outside the grid only)."""
        z = np.asarray(states, float)
        z = z if self.transform is None else z @ self.transform.T
        inside = np.ones(z.shape[:-1], dtype=bool)
        for i, a in enumerate(self.table.state_axes):
            inside &= (z[..., i] >= a[0]) & (z[..., i] <= a[-1])
        v = self._grid.interpolate(self._value, z)
        return np.where(inside & ((v < 0.1 * self.fail_cost) | (not basin)), v, np.inf)

    def contains(self, *x) -> np.ndarray:
        """True where the state is inside the grid and its cost-to-go is well below a fall."""
        z = self._z(x)
        inside = np.ones(z.shape[:-1], dtype=bool)
        for i, a in enumerate(self.table.state_axes):
            inside &= (z[..., i] >= a[0]) & (z[..., i] <= a[-1])
        return inside & (self._grid.interpolate(self._value, z) < 0.1 * self.fail_cost)


def stopping_search(tops, law: StandingLaw, p=None, nodes: int = 200, points: int = 400_000, basin: bool = True,
                    **candidates):
    """The best stopping step from each TOP state by trying every candidate (the exhaustive search).

    ``tops``: one TOP state (the spec's ``top_names``) or N of them, shape (N, d).
    One step of the Poincare model per candidate action (the spec's
    ``landings``, ``nodes`` TOP states integrated together), its post-impact
    state scored by the standing law's cost-to-go.  Returns (actions (N, k)
    in the spec's ``stop_action_names`` order, post-impact value (N,)); the
    value is inf where no candidate lands in the standing basin (with
    ``basin=False``: the best landing on the law's grid, in the basin or not;
    inf where none lands on the grid).
    """
    p = law.params if p is None else p
    tops = np.atleast_2d(np.asarray(tops, float))
    if tops.ndim != 2 or tops.shape[1] > len(law.spec.top_names):
        raise ValueError(f"a stopping step starts from TOP states {law.spec.top_names}, got shape {tops.shape}")
    n = tops.shape[0]
    best_a = np.full((n, len(law.spec.stop_action_names)), np.nan)
    best_v = np.full(n, np.inf)
    for lo in range(0, n, nodes):
        actions, states, ok = law.spec.landings(tops[lo:lo + nodes], p, **candidates)
        m = states.shape[1]
        for a in range(0, ok.shape[0], max(1, points // m)):
            b = min(ok.shape[0], a + max(1, points // m))
            v = np.where(ok[a:b], law.score(states[a:b], basin), np.inf)
            k = np.argmin(v, axis=1)
            best_a[lo + a:lo + b] = actions[k]
            best_v[lo + a:lo + b] = v[np.arange(b - a), k]
    best_a[~np.isfinite(best_v)] = np.nan
    return best_a, best_v


def stopping_value(tops, actions, law: StandingLaw, p=None) -> np.ndarray:
    """The post-impact cost-to-go of given stopping steps (N, k) from TOP states (N, d), by the
    one-step model (the spec's ``land``); inf where the step does not land in the basin."""
    p = law.params if p is None else p
    states, ok = law.spec.land(np.atleast_2d(np.asarray(tops, float)), np.atleast_2d(np.asarray(actions, float)), p)
    return np.where(ok, law.score(states), np.inf)


STOP_DIR = "stopping"       # the stopping table's directory inside the standing law's


def design_stopping_table(law: StandingLaw, p=None) -> PolicyTable:
    """The stopping table of ``law``: the searched stopping step at every node of the spec's TOP grid.

    A PolicyTable over the TOP state (``stopping_axes``) with the step's
    actions and its post-impact cost-to-go as the value.  Where no step lands
    in the basin, the node keeps the best landing on the law's grid and its
    cost-to-go (at or above a tenth of a fall: the cost-to-go is continuous,
    so interpolating it places the basin's edge between the nodes), capped at
    the fail cost; where none lands on the grid, the fail cost and the
    nearest such node's step.  :func:`stopping_step` interpolates it
    multilinearly.
    """
    from scipy.ndimage import distance_transform_edt
    p = law.params if p is None else p
    spec = law.spec
    axes = spec.stopping_axes(p)
    grid = Grid(axes)
    actions, value = stopping_search(grid.points(), law, p, basin=False)
    value = np.minimum(value, law.fail_cost)
    if not np.any(value < 0.1 * law.fail_cost):
        raise ValueError("no stopping step from any TOP of the stopping grid lands in the standing basin")
    landed = np.isfinite(actions[:, 0]).reshape(grid.shape)
    near = distance_transform_edt(~landed, return_distances=False, return_indices=True)
    flat = np.ravel_multi_index(tuple(near), grid.shape).reshape(-1)
    reach = value < 0.1 * law.fail_cost
    meta = {"params": p.to_dict(), "standing": spec.to_dict(),
            "standing_law_sha256": law.table.metadata.get("content_sha256", ""),
            "stopping": {"reachable_nodes": int(reach.sum()), "nodes": int(grid.size),
                         "fail_cost": law.fail_cost},
            "equilibrium": {"forward_speed": 0.0, "top_pitch_rate": 0.0}}
    return PolicyTable(spec.model.removesuffix("_stand") + "_stop", 0.0, spec.top_names, axes,
                       spec.stop_action_names,
                       {name: actions[flat, i] for i, name in enumerate(spec.stop_action_names)},
                       value, metadata=meta)


def save_stopping_table(table: PolicyTable, directory) -> None:
    """Write the stopping table beside its standing law (``directory/stopping``, the policy file format)."""
    from pathlib import Path
    from .design import save_library
    save_library([table], Path(directory) / STOP_DIR)


def load_stopping_table(law: StandingLaw, directory) -> PolicyTable | None:
    """The stopping table shipped beside ``law`` in ``directory`` (None if there is none).

    Verified like every policy file; a table made for another standing law or
    another walker is refused (PolicyFileError); one made for other model
    parameters than the law's is not used (None: the search answers).
    """
    from pathlib import Path
    from .policy import PolicyFileError, PolicyLibrary
    where = Path(directory) / STOP_DIR
    if not where.is_dir():
        return None
    table = PolicyLibrary.load(where).policies[0]
    spec = law.spec
    if (table.model != spec.model.removesuffix("_stand") + "_stop" or table.state_names != spec.top_names
            or table.action_names != spec.stop_action_names):
        raise PolicyFileError(where, f"not a stopping table of model {spec.body!r} (model {table.model!r})")
    if table.metadata.get("standing_law_sha256") != law.table.metadata.get("content_sha256"):
        raise PolicyFileError(where, "the stopping table was made for another standing law; rerun "
                                     f"`walker_dp solve-stand --model {spec.body} --out {directory}`")
    if table.metadata.get("params") != law.params.to_dict():
        return None                   # made for other model parameters: the search answers instead
    return table


def stopping_step(top, law: StandingLaw, p=None, **candidates):
    """``(step_angle, ankle_torque[, third action], post-impact value)`` of the stopping step.

    ``top`` is the TOP state the stopping step starts from: the planar
    walker's pitch rate (a float), the torso's ``(pitch_rate, torso_angle,
    torso_rate)``.  With the law's stopping table (``law.stopping``, shipped
    beside it) the step is the table's multilinear interpolation at ``top``
    and the value the interpolated post-impact cost-to-go of the nodes
    (microseconds); without one, or for other parameters or candidates, it is
    :func:`stopping_search` (one step of the Poincare model per candidate).
    Returns None if no step lands in the standing basin (walk slower first):
    with the table, when the interpolated value (a node without a step
    counting as a fall) is not below a tenth of a fall, the law's own basin
    test.
    """
    table = law.stopping
    if table is None or (p is not None and p != law.params) or candidates:
        actions, value = stopping_search(np.atleast_1d(np.asarray(top, float))[None, :], law, p, **candidates)
        if not np.isfinite(value[0]):
            return None
        return tuple(float(a) for a in actions[0]) + (float(value[0]),)
    pts = np.atleast_1d(np.asarray(top, float))
    index, weight = table.grid.weights(pts)
    value = float(np.sum(table.value.reshape(-1)[index] * weight))
    if value >= 0.1 * law.fail_cost:          # the law's basin test, on the nodes' values
        return None
    acts = (table.actions[n] for n in table.action_names)      # clipped as PolicyTable.lookup does
    return tuple(float(np.clip(np.sum(a.reshape(-1)[index] * weight), a.min(), a.max())) for a in acts) + (value,)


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
    extra: np.ndarray = None  # the walker's second coordinate and rate every tick (torso: psi, nu), (n, 2)


MODE_CODE = {"walk": 0, "stopping": 1, "stand": 2}
REST_TOL = 0.02


def _policy_state(sim) -> tuple:
    """The Poincare state a walking policy looks up at the latest TOP (pitch rate, then the TOP extras)."""
    top = sim.hooks.top_name
    return (sim.last_top_rate,) + ((getattr(sim, top)[0],) if top else ())


def run_walk_stop_stand(walk_policy, law: StandingLaw, resume_policy=None, slow_policy=None,
                        walk_for=5.0, stand_for=60.0, walk_again=10.0, record_every=1, p=None,
                        rest_tol: float = REST_TOL) -> StopStandRun:
    """Walk with ``walk_policy`` from standing, stop at the first TOP after ``walk_for`` s,
    stand for ``stand_for`` s after coming to rest, then walk with ``resume_policy``.

    If no single step reaches the standing basin, the walker first walks with
    ``slow_policy`` (the library's slowest) until one does.  The simulator is
    the law's body's.  At rest: ``|theta| < rest_tol`` and ``|omega| < rest_tol``.
    """
    from walker_sim.simulator import simulator_class
    p = law.params if p is None else p
    sim = simulator_class(law.spec.body)(p)
    sim.set_action(*walk_policy.action(*_policy_state(sim)))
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
                st = stopping_step(law.spec.top_state(sim), law, p)
                if st is None:
                    active = slow_policy or active
                    sim.set_action(*active.action(*_policy_state(sim)))
                else:
                    stop_t = sim.time
                    sim.request_stop(st[0], st[1], law, *st[2:-1])
            else:
                sim.set_action(*active.action(*_policy_state(sim)))
            if sim.mode == "walk":
                tops.append((ev.time, ev.pitch_rate, active.equilibrium["top_pitch_rate"]))
        if sim.mode == "stand":
            if np.isnan(rest_t) and sim.at_rest(rest_tol):
                rest_t = sim.time
            if not np.isnan(rest_t) and sim.time >= rest_t + stand_for and resume_policy is not None:
                active = resume_policy
                resume_t = sim.time
                ev = sim.release_stand()        # the standing state is the TOP the policy answers
                sim.set_action(*active.action(*_policy_state(sim)))
                tops.append((ev.time, ev.pitch_rate, active.equilibrium["top_pitch_rate"]))
                end = min(end, sim.time + walk_again)
            elif not np.isnan(rest_t) and resume_policy is None and sim.time >= rest_t + stand_for:
                break
        if sim.at_boundary:
            n += 1
            if n % record_every == 0:
                log.append((sim.time, sim.theta, sim.omega, sim.ankle_torque, MODE_CODE[sim.mode],
                            sim.y[1], sim.y[3]))
    columns = [np.array(c) for c in zip(*log)] if log else [np.array([])] * 7
    return StopStandRun(*columns[:5], tops, stop_t, rest_t, resume_t, sim.fallen, sim.fall_reason,
                        np.stack(columns[5:], axis=-1) if log else np.zeros((0, 2)))
