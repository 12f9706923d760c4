"""Transition tables and value / policy iteration (paper equations (1)-(2)).

The Poincare step map is evaluated once per (state grid point, action) pair
and stored as a :class:`TransitionTable`: the multilinear stencil of the next
state, the step time and whether the step fails.  A policy for one desired
velocity then only needs the one-step cost array and a DP solve over that
table, so the expensive physics is shared by all policies on a grid.

Value iteration is the paper's method: exhaustive search over all discretised
actions, ``V(x) <- min_u c(x, u) + gamma V(f(x, u))`` with multilinear lookups.
Policy iteration solves the same Bellman equation on the same table (exact
policy evaluation by a sparse linear solve) and reaches the same fixed point
in a handful of iterations; a test checks that both give the same policy.
Failures (falls) are terminal with a cost far above any walking cost.

A *stochastic* table (``disturbances`` of :func:`build_table`: K fixed
samples ``d_k`` of a disturbance with probabilities ``q_k``, e.g. the next
foothold's height change) holds the step map of every (state, action,
sample); its stencil has K * 2**ndim entries whose weights carry ``q_k`` and
vanish on the samples that fall, so the Bellman update takes the expectation

    Q(x, u) = sum_k q_k [ (1 - f_k) (c_k + gamma V(x'_k)) + f_k F ]

(``f_k``: sample k falls, ``F`` the fail cost) with the same code: the
expected value is the same stencil sum, the expected cost is reduced from the
per-sample costs once per solve, and a policy's evaluation is still one
sparse solve.  K = 1 with the sample 0 is the deterministic table bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .grid import Grid, tensor_product

FAIL_COST = 1e7  # terminal cost of a fall: > 1e5 so no policy falls on purpose


@dataclass(frozen=True)
class SolverOptions:
    """Options of the DP solve, in one place.

    discount:   gamma per step (paper: 0.99).
    method:     'policy_iteration' (exact evaluation, default) or
                'value_iteration' (the paper's plain sweeps).
    tol:        value iteration stops when max |V_k+1 - V_k| < tol.
    max_iter:   cap on sweeps (VI) or improvement steps (PI).
    fail_cost:  terminal cost of a failed step.
    callback:   called as callback(iteration, V, policy) after each iteration.
    """

    discount: float = 0.99
    method: str = "policy_iteration"
    tol: float = 1e-9
    max_iter: int = 20000
    fail_cost: float = FAIL_COST
    callback: Callable | None = field(default=None, compare=False)


@dataclass
class TransitionTable:
    """Physics of one model on one state grid and action set.

    Shapes: S grid points, A actions, C = 2**ndim stencil corners.  A
    stochastic table (``sample_weights`` given, K samples) holds
    ``next_state`` (S, A, K, ndim), ``step_time`` and ``reason`` (S, A, K);
    ``failed`` (S, A) is then "falls on every sample", ``fail_prob`` (S, A)
    the probability of a fall, and the stencil (S, A, K * C) is weighted by
    the samples' probabilities (0 on the samples that fall).
    """

    state_grid: Grid
    action_names: tuple
    action_axes: tuple            # one 1-D array per action dimension
    actions: np.ndarray           # (A, n_action_dims), tensor product of the axes
    next_state: np.ndarray        # (S, A, ndim), nan where failed
    step_time: np.ndarray         # (S, A), nan where failed
    failed: np.ndarray            # (S, A) bool
    reason: np.ndarray            # (S, A) int8 failure reason
    index: np.ndarray = None      # (S, A, C) int32 stencil into the value table ((S, A, K C) stochastic)
    weight: np.ndarray = None     # (S, A, C) float64 stencil weights
    samples: np.ndarray = None         # (K,) disturbance samples (stochastic tables; None: deterministic)
    sample_weights: np.ndarray = None  # (K,) their probabilities (sum 1)
    fail_prob: np.ndarray = None       # (S, A) probability of a fall (stochastic tables)

    def __post_init__(self):
        if self.sample_weights is not None:
            self._stochastic_stencil()
        elif self.index is None:
            safe = np.where(self.failed[..., None], self.state_grid.points()[:, None, :],
                            self.next_state)
            index, weight = self.state_grid.weights(safe)
            self.index = index.astype(np.int32)
            self.weight = np.where(self.failed[..., None], 0.0, weight)

    def _stochastic_stencil(self):
        q = np.asarray(self.sample_weights, dtype=float)
        self.sample_weights = q
        sf = self.sample_failed
        self.fail_prob = sf.astype(float) @ q
        if self.index is None:
            safe = np.where(sf[..., None], self.state_grid.points()[:, None, None, :], self.next_state)
            index, weight = self.state_grid.weights(safe)                  # (S, A, K, C)
            weight = np.where(sf[..., None], 0.0, weight) * q[:, None]
            S, A = sf.shape[:2]
            self.index = index.astype(np.int32).reshape(S, A, -1)
            self.weight = weight.reshape(S, A, -1)

    @property
    def stochastic(self) -> bool:
        return self.sample_weights is not None

    @property
    def sample_failed(self) -> np.ndarray:
        """(S, A, K) bool: which samples fall (stochastic tables)."""
        return self.reason != 0

    @property
    def n_states(self) -> int:
        return self.failed.shape[0]

    @property
    def n_actions(self) -> int:
        return self.failed.shape[1]

    def expected_value(self, values):
        """sum_k w_k V[i_k] for every (state, action): shape (S, A)."""
        return np.einsum("sak,sak->sa", values[self.index], self.weight)


def midpoint_uniform(amplitude: float, n: int):
    """(samples, weights): the n-point midpoint rule of uniform[-amplitude, amplitude]."""
    k = np.arange(n)
    return amplitude * ((2.0 * k + 1.0) / n - 1.0), np.full(n, 1.0 / n)


def build_table(step_fn, state_grid: Grid, action_names, action_axes, chunk: int = 64,
                disturbances=None) -> TransitionTable:
    """Evaluate ``step_fn(states (S, A, d), actions (S, A, k))`` over grid x actions.

    ``step_fn`` returns ``(next_state (..., d), step_time (...), reason (...))``.
    With ``disturbances = (samples (K,), probabilities (K,))`` the table is
    stochastic: ``step_fn(states (n, A K, d), actions (n, A K, k), samples (n, A K))``
    is evaluated for every sample (the sample index fastest; the results are
    reshaped to (S, A, K, ...)).
    States are processed in chunks to bound memory (chunk / K states with samples).
    """
    action_axes = tuple(np.asarray(a, dtype=float) for a in action_axes)
    actions = tensor_product(action_axes)
    states = state_grid.points()
    S, A, d = states.shape[0], actions.shape[0], state_grid.ndim
    if disturbances is not None:
        samples, q = (np.asarray(a, dtype=float).reshape(-1) for a in disturbances)
        if samples.size < 1 or samples.shape != q.shape or not np.all(np.isfinite(samples)) \
                or np.any(q < 0) or abs(q.sum() - 1.0) > 1e-12:
            raise ValueError("disturbances: K >= 1 finite samples with probabilities >= 0 summing to 1")
        extra, chunk = (samples.size,), max(1, chunk // samples.size)
    else:
        extra = ()
    next_state = np.empty((S, A, *extra, d))
    step_time = np.empty((S, A, *extra))
    reason = np.empty((S, A, *extra), dtype=np.int8)
    for lo in range(0, S, chunk):
        hi = min(S, lo + chunk)
        xs = np.broadcast_to(states[lo:hi, None, :], (hi - lo, A, d))
        us = np.broadcast_to(actions[None, :, :], (hi - lo, A, actions.shape[1]))
        if extra:   # flat (n, A K) arguments, the sample fastest: the same array layout as without samples
            n, K = hi - lo, samples.size
            nx, t, r = step_fn(np.repeat(xs, K, axis=1), np.repeat(us, K, axis=1),
                               np.broadcast_to(np.tile(samples, A), (n, A * K)))
            nx, t, r = nx.reshape(n, A, K, d), t.reshape(n, A, K), r.reshape(n, A, K)
        else:
            nx, t, r = step_fn(xs, us)
        next_state[lo:hi] = nx
        step_time[lo:hi] = t
        reason[lo:hi] = r
    if extra:
        return TransitionTable(state_grid, tuple(action_names), action_axes, actions, next_state, step_time,
                               np.all(reason != 0, axis=-1), reason, samples=samples, sample_weights=q)
    failed = reason != 0
    return TransitionTable(state_grid, tuple(action_names), action_axes, actions,
                           next_state, step_time, failed, reason)


def q_values(table: TransitionTable, cost, values, options: SolverOptions):
    """Q(x, u) = c(x, u) + gamma V(f(x, u)); failed steps cost fail_cost and end."""
    q = cost + options.discount * table.expected_value(values)
    return np.where(table.failed, options.fail_cost, q)


def _masked_cost(table, cost, fail_cost: float = FAIL_COST):
    """The one-step cost (S, A) of ``table``, 0 where the step certainly fails.

    On a stochastic table ``cost`` may be per sample (S, A, K): it is reduced
    to the expectation ``sum_k q_k [(1 - f_k) c_k + f_k F]``.
    """
    if table.stochastic and np.ndim(cost) == table.reason.ndim:
        c = np.where(table.sample_failed, 0.0, np.nan_to_num(cost, nan=0.0, posinf=0.0))
        cost = np.einsum("sak,k->sa", c, table.sample_weights) + table.fail_prob * fail_cost
    return np.where(table.failed, 0.0, np.nan_to_num(cost, nan=0.0, posinf=0.0))


def value_iteration(table: TransitionTable, cost, options: SolverOptions = SolverOptions(), v0=None):
    """Plain value iteration (paper eqs. 1-2). Returns (V, policy, sweeps)."""
    cost = _masked_cost(table, cost, options.fail_cost)
    values = np.zeros(table.n_states) if v0 is None else np.asarray(v0, dtype=float).copy()
    policy = np.zeros(table.n_states, dtype=np.int64)
    for k in range(1, options.max_iter + 1):
        q = q_values(table, cost, values, options)
        policy = np.argmin(q, axis=1)
        new = q[np.arange(table.n_states), policy]
        delta = np.max(np.abs(new - values))
        values = new
        if options.callback:
            options.callback(k, values, policy)
        if delta < options.tol:
            break
    # greedy policy with respect to the converged values
    q = q_values(table, cost, values, options)
    policy = np.argmin(q, axis=1)
    return values, policy, k


def sparse_values(index, weight, cost, discount: float):
    """V solving (I - gamma P) V = c, P the sparse matrix of the stencils ``index``, ``weight`` (S, K)."""
    S = index.shape[0]
    rows = np.repeat(np.arange(S), index.shape[1])
    P = sp.csr_matrix((weight.ravel(), (rows, index.ravel())), shape=(S, S))
    return spla.spsolve((sp.identity(S, format="csr") - discount * P).tocsc(), cost)


def evaluate_policy(table: TransitionTable, cost, policy, options: SolverOptions):
    """Exact V of a fixed policy: solve (I - gamma P_pi) V = c_pi (sparse)."""
    rows = np.arange(table.n_states)
    c = np.where(table.failed[rows, policy], options.fail_cost, cost[rows, policy])
    return sparse_values(table.index[rows, policy], table.weight[rows, policy], c, options.discount)


def improved(q, policy):
    """Howard's improvement of ``policy`` on Q (S, A), or None when no action improves.

    The current action is kept unless another is better by more than a
    relative 1e-12, so floating-point ties cannot make the iteration cycle.
    """
    rows = np.arange(q.shape[0])
    best = np.argmin(q, axis=1)
    current = q[rows, policy]
    improve = q[rows, best] < current - 1e-12 * np.maximum(1.0, np.abs(current))
    return np.where(improve, best, policy) if np.any(improve) else None


def policy_iteration(table: TransitionTable, cost, options: SolverOptions = SolverOptions()):
    """Howard policy iteration on the same Bellman equation (see :func:`improved`).

    Returns (V, policy, iterations).
    """
    cost = _masked_cost(table, cost, options.fail_cost)
    policy = np.argmin(np.where(table.failed, options.fail_cost, cost), axis=1)
    values = evaluate_policy(table, cost, policy, options)
    for k in range(1, options.max_iter + 1):
        new = improved(q_values(table, cost, values, options), policy)
        if options.callback:
            options.callback(k, values, policy)
        if new is None:
            break
        policy = new
        values = evaluate_policy(table, cost, policy, options)
    return values, policy, k


def solve(table: TransitionTable, cost, options: SolverOptions = SolverOptions()):
    """Solve with ``options.method``. Returns (V, policy indices, iterations)."""
    if options.method == "policy_iteration":
        return policy_iteration(table, cost, options)
    if options.method == "value_iteration":
        return value_iteration(table, cost, options)
    raise ValueError(f"unknown DP method {options.method!r}; use 'policy_iteration' or 'value_iteration'")
