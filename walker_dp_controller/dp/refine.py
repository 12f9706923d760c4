"""Coarse-to-fine action search: exhaustive on the table's grid, then a compass search around the optima.

The paper searches every action of one grid and mentions "more sophisticated
search algorithms" for the minimisation.  This is ours, one implementation
for every walker whose problem sets ``grid.refine_levels`` (the walker with a
torso, the 3D walker with roll):

1. solve the DP exhaustively on the transition table (:mod:`.solver`);
2. start ``refine_starts`` tracks per state: the exhaustive optimum and the
   next-best table actions that are local minima of Q
   (:func:`local_minima_starts`);
3. level ``l = 1 .. levels``, up to ``refine_rounds`` rounds each: for every
   track that moved, evaluate its centre and the actions offset by plus or
   minus ``step / 2**l`` in each of the ``m`` actions (``3**m``; an action
   whose step is 0 is held) by the problem's batch step map
   (:meth:`Problem.candidate_steps
   <walker_dp_controller.problems.base.Problem.candidate_steps>`, through a
   :class:`StepCache`), re-solve the DP over the table's best actions plus
   the best candidates so far (exact policy iteration on the enlarged,
   state-dependent action set), and move each centre to its best candidate;
   after the first level only the DP's own choice is refined;
4. exactness: if any table action outside those kept for the rounds improves
   on the result, re-solve over every table action plus the candidates.

So the result is never worse than the exhaustive search on the table
(tested), and its action resolution is ``2**levels`` times finer.  How often
it finds what an exhaustive search over the fine grid finds is measured by
``test/test_action_search.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import Grid, tensor_product
from .solver import SolverOptions, TransitionTable, improved, sparse_values


@dataclass
class Block:
    """Transitions of one set of columns of the action search (shared or per state)."""

    index: np.ndarray     # (S, c, K) stencil into the value table
    weight: np.ndarray    # (S, c, K), zero where failed
    failed: np.ndarray    # (S, c)
    cost: np.ndarray      # (S, c), finite where not failed
    actions: np.ndarray   # (S, c, m), or (c, m) when shared by every state

    def q(self, values, options: SolverOptions):
        ev = np.einsum("sak,sak->sa", values[self.index], self.weight)
        return np.where(self.failed, options.fail_cost, self.cost + options.discount * ev)


def table_block(table: TransitionTable, cost) -> Block:
    """The table's columns as a block (the actions shared by every state)."""
    return Block(table.index, table.weight, table.failed,
                 np.where(table.failed, 0.0, np.nan_to_num(cost, nan=0.0, posinf=0.0)), table.actions)


def block_from_steps(grid: Grid, states, next_state, failed, actions, cost) -> Block:
    """A block of per-state candidates: next states (S, c, n), failed (S, c), actions (S, c, m), cost (S, c)."""
    safe = np.where(failed[..., None], states[:, None, :], next_state)
    index, weight = grid.weights(safe)
    return Block(index.astype(np.int32), np.where(failed[..., None], 0.0, weight), failed,
                 np.where(failed, 0.0, np.nan_to_num(cost, nan=0.0, posinf=0.0)), actions)


def columns(blocks, policy):
    """(block, mask of the states, column within the block) for each block's share of ``policy``."""
    lo = 0
    for b in blocks:
        hi = lo + b.failed.shape[1]
        m = (policy >= lo) & (policy < hi)
        yield b, m, policy[m] - lo
        lo = hi


def column_actions(blocks, policy) -> np.ndarray:
    """The action (S, m) of each state's column ``policy`` over the blocks."""
    out = np.empty((policy.size, blocks[0].actions.shape[-1]))
    for b, m, j in columns(blocks, policy):
        out[m] = b.actions[j] if b.actions.ndim == 2 else b.actions[np.nonzero(m)[0], j]
    return out


def block_policy_iteration(blocks, options: SolverOptions = SolverOptions(), policy=None):
    """Howard policy iteration over the union of the blocks' columns (state-dependent actions).

    Same Bellman equation and tie rule as :func:`walker_dp_controller.dp.solver.policy_iteration`;
    columns are numbered block after block.  Returns (V, policy, iterations).
    """
    S = blocks[0].failed.shape[0]
    rows = np.arange(S)

    def evaluate(policy):
        K = blocks[0].index.shape[2]
        idx = np.empty((S, K), dtype=np.int64)
        w = np.empty((S, K))
        c = np.empty(S)
        for b, m, j in columns(blocks, policy):
            idx[m], w[m] = b.index[rows[m], j], b.weight[rows[m], j]
            c[m] = np.where(b.failed[rows[m], j], options.fail_cost, b.cost[rows[m], j])
        return sparse_values(idx, w, c, options.discount)

    if policy is None:
        q = np.concatenate([np.where(b.failed, options.fail_cost, b.cost) for b in blocks], axis=1)
        policy = np.argmin(q, axis=1)
    values = evaluate(policy)
    for k in range(1, options.max_iter + 1):
        new = improved(np.concatenate([b.q(values, options) for b in blocks], axis=1), policy)
        if new is None:
            break
        policy = new
        values = evaluate(policy)
    return values, policy, k


def offsets(step) -> np.ndarray:
    """The ``3**m`` unit offsets (c, m) of a round, the centre first; 0 in the held actions."""
    grids = [np.array([0.0, -1.0, 1.0]) if s > 0 else np.array([0.0]) for s in step]
    return tensor_product(grids)


def local_minima_starts(q, axis_sizes, starts: int) -> np.ndarray:
    """Per state, the ``starts`` best table actions that are local minima of Q along every action axis.

    ``q`` (S, A) over the table's tensor-product actions (C order, ``axis_sizes``).
    Returns column indices (S, starts), best first; a state with fewer minima
    repeats its best.
    """
    S = q.shape[0]
    qa = q.reshape((S,) + tuple(axis_sizes))
    is_min = np.ones(qa.shape, dtype=bool)
    for d in range(1, qa.ndim):
        n = qa.shape[d]
        if n < 2:
            continue
        lo = [slice(None)] * qa.ndim
        hi = [slice(None)] * qa.ndim
        lo[d], hi[d] = slice(0, n - 1), slice(1, n)
        is_min[tuple(lo)] &= qa[tuple(lo)] <= qa[tuple(hi)]
        is_min[tuple(hi)] &= qa[tuple(hi)] <= qa[tuple(lo)]
    ranked = np.where(is_min.reshape(S, -1), q, np.inf)
    k = min(starts, q.shape[1])
    top = np.argpartition(ranked, k - 1, axis=1)[:, :k] if k < q.shape[1] else np.tile(np.arange(k), (S, 1))
    rows = np.arange(S)[:, None]
    top = np.take_along_axis(top, np.argsort(ranked[rows, top], axis=1, kind="stable"), axis=1)
    best = np.argmin(q, axis=1)
    top[:, 0] = best
    return np.where(np.isfinite(ranked[rows, top]), top, best[:, None])


class StepCache:
    """The step map's results for (state, action) pairs on the search's finest lattice, evaluated once.

    The step map does not depend on the desired velocity, and the rounds of a
    compass search revisit the actions next to the last centre, so most
    candidates of a round were evaluated before, for another velocity, track
    or round.  Actions are keyed by their lattice coordinates ``(a - lo) /
    (step / 2**levels)``; an action off the lattice (none, unless a bound is
    not on it) is evaluated every time.
    """

    def __init__(self, problem, states, step, lo, hi, levels: int, dtype):
        self.problem, self.states, self.dtype = problem, states, dtype
        self.lo = lo
        self.h = np.where(step > 0, step / 2 ** levels, 1.0)
        self.n = np.where(step > 0, np.round((hi - lo) / self.h).astype(np.int64) + 1, 1)
        self.codes = np.empty(0, dtype=np.int64)
        self.results = None
        self.evaluated = 0

    def _code(self, si, actions):
        k = np.round((actions - self.lo) / self.h).astype(np.int64)
        on = np.all(np.abs(self.lo + k * self.h - actions) < 1e-9, axis=1) & np.all((k >= 0) & (k < self.n), axis=1)
        code = si.astype(np.int64)
        for d in range(k.shape[1]):
            code = code * self.n[d] + k[:, d]
        return np.where(on, code, -1)

    def steps(self, si, actions):
        """(next states, step time, failed) of states ``si`` (indices) and actions (N, m)."""
        code = self._code(si, actions)
        on, off = np.nonzero(code >= 0)[0], np.nonzero(code < 0)[0]   # off the lattice: not cached
        uniq, first = np.unique(code[on], return_index=True)
        fresh = ~np.isin(uniq, self.codes)
        n_new = int(fresh.sum())
        todo = np.concatenate([on[first[fresh]], off])
        self.evaluated += todo.size
        res = self.problem.candidate_steps(self.states[si[todo]], actions[todo], dtype=self.dtype) \
            if todo.size else None
        if n_new:
            codes = np.concatenate([self.codes, uniq[fresh]])
            order = np.argsort(codes, kind="stable")
            parts = [r[:n_new] for r in res]
            self.results = [f[order] for f in parts] if self.results is None else \
                [np.concatenate([c, f])[order] for c, f in zip(self.results, parts)]
            self.codes = codes[order]
        out = [np.empty((code.size,) + r.shape[1:], dtype=r.dtype) for r in (res or self.results)]
        if off.size:
            for o, r in zip(out, res):
                o[off] = r[n_new:]
        if on.size:
            at = np.searchsorted(self.codes, code[on])
            for o, r in zip(out, self.results):
                o[on] = r[at]
        return tuple(out)


def _compact(blocks, policy, n_keep: int, values, options: SolverOptions):
    """The candidate blocks ``blocks[1:]`` merged into one of each state's best ``n_keep`` columns by Q.

    The policy's column is kept.  Returns (blocks, policy) with the policy renumbered.
    """
    S = policy.size
    k0 = blocks[0].failed.shape[1]
    cands = blocks[1:]
    q = np.concatenate([b.q(values, options) for b in cands], axis=1)
    rows = np.arange(S)
    in_c = policy >= k0
    q[rows[in_c], policy[in_c] - k0] = -np.inf
    n = min(n_keep, q.shape[1])
    top = np.argpartition(q, n - 1, axis=1)[:, :n] if n < q.shape[1] else np.tile(np.arange(n), (S, 1))
    top = np.take_along_axis(top, np.argsort(np.take_along_axis(q, top, axis=1), axis=1, kind="stable"), axis=1)
    r = rows[:, None]
    cat = [np.concatenate([getattr(b, f) for b in cands], axis=1) for f in ("index", "weight", "failed", "cost")]
    acts = np.concatenate([b.actions if b.actions.ndim == 3 else np.broadcast_to(b.actions, (S,) + b.actions.shape)
                           for b in cands], axis=1)
    merged = Block(cat[0][r, top], cat[1][r, top], cat[2][r, top], cat[3][r, top], acts[r, top])
    return [blocks[0], merged], np.where(in_c, k0, policy)


def refine_policies(problem, table: TransitionTable, velocities, solved,
                    options: SolverOptions = SolverOptions(), dtype=np.float32, keep: int = 64,
                    levels: int | None = None, rounds: int | None = None, starts: int | None = None,
                    keep_candidates: int = 32):
    """Local search around each state's optima: ``levels`` step halvings of up to ``rounds`` rounds, ``starts`` tracks.

    Defaults from ``problem.grid``: ``refine_levels``, ``refine_rounds``
    (1), ``refine_starts`` (1).  ``solved`` is one (values, policy index) per
    velocity from the exhaustive search on ``table``.  Track 0 starts at each
    state's exhaustive optimum, the others at the next-best table actions that
    are local minima of Q (:func:`local_minima_starts`): a compass search
    from each.  A round evaluates, for every track that moved in the last
    round, its centre and the actions offset by plus or minus the level's
    step in each action (all velocities in one :meth:`problem.candidate_steps`
    call), re-solves the DP over the table's best ``keep`` actions per state
    plus the best ``keep_candidates`` candidates so far, and moves each
    track's centre to its best candidate by Q; a level ends when no centre
    moves.  The step, bounds and held actions are
    :meth:`problem.local_search`.  The final check over every table action
    keeps the result exact.  Returns one (values, actions (S, m), info) per
    velocity, info: ``refine_iterations`` (policy iterations) and
    ``refine_candidates`` (step-map evaluations).
    """
    g = problem.grid
    levels = getattr(g, "refine_levels", 0) if levels is None else levels
    rounds = getattr(g, "refine_rounds", 1) if rounds is None else rounds
    starts = getattr(g, "refine_starts", 1) if starts is None else starts
    step, lo, hi = (np.asarray(a, dtype=float) for a in problem.local_search())
    sg = table.state_grid
    states = sg.points()
    S, m = states.shape[0], step.size
    offs = offsets(step)
    c3 = offs.shape[0]
    terms = problem.cost_terms(table)
    base = [table_block(table, problem.cost(terms, v)) for v in velocities]
    values = [V for V, _ in solved]
    blocks, pols, centres = [], [], []
    sizes = [a.size for a in table.action_axes]
    rows = np.arange(S)[:, None]
    for b, V, (_, pi) in zip(base, values, solved):
        q = b.q(V, options)
        k = min(keep, q.shape[1])
        top = np.argpartition(q, k - 1, axis=1)[:, :k]
        top[:, 0] = pi                       # the current optimum first
        blocks.append([Block(b.index[rows, top], b.weight[rows, top], b.failed[rows, top],
                             b.cost[rows, top], table.actions[top])])
        pols.append(np.zeros(S, dtype=np.int64))
        st = local_minima_starts(q, sizes, starts)
        st[:, 0] = pi
        centres.append(table.actions[st])    # (S, starts, m)
    nv = len(velocities)
    iters, evaluated = [0] * nv, [0] * nv
    cache = StepCache(problem, states, step, lo, hi, levels, dtype)
    for level in range(1, levels + 1):
        delta = step / 2 ** level
        if level > 1:       # the basins are chosen: the finer levels polish the DP's own choice
            centres = [column_actions(blocks[i], pols[i])[:, None, :] for i in range(nv)]
        tracks = centres[0].shape[1]
        C = tracks * c3
        active = [np.ones((S, tracks), dtype=bool) for _ in range(nv)]
        for _ in range(rounds):
            cand = [np.clip(u[:, :, None, :] + offs * delta, lo, hi).reshape(S, C, m) for u in centres]
            sel = [np.nonzero(np.repeat(a, c3, axis=1)) for a in active]     # (state, column) to evaluate
            n_sel = [s_[0].size for s_ in sel]
            if sum(n_sel) == 0:
                break
            nxt, step_time, failed = cache.steps(np.concatenate([s_[0] for s_ in sel]),
                                                 np.concatenate([cd[s_] for cd, s_ in zip(cand, sel)]))
            at = 0
            for i, v in enumerate(velocities):
                si, ci = sel[i]
                part = slice(at, at + si.size)
                at += si.size
                if si.size == 0:
                    continue
                evaluated[i] += si.size
                nx = np.broadcast_to(states[:, None, :], (S, C, states.shape[1])).copy()
                ti = np.full((S, C), np.nan)
                fi = np.ones((S, C), dtype=bool)                  # not evaluated: never chosen
                nx[si, ci], ti[si, ci], fi[si, ci] = nxt[part], step_time[part], failed[part]
                c = problem.cost_from_actions(dict(zip(problem.action_names, np.moveaxis(cand[i], -1, 0))), ti, v)
                blk = block_from_steps(sg, states, nx, fi, cand[i], c)
                blocks[i].append(blk)
                values[i], pols[i], it = block_policy_iteration(blocks[i], options, pols[i])
                iters[i] += it
                best = np.argmin(blk.q(values[i], options).reshape(S, tracks, c3), axis=2)   # (S, tracks)
                active[i] = best != 0
                centres[i] = np.take_along_axis(cand[i].reshape(S, tracks, c3, m),
                                                best[:, :, None, None], axis=2)[:, :, 0]
                blocks[i], pols[i] = _compact(blocks[i], pols[i], keep_candidates, values[i], options)
            if not any(a.any() for a in active):
                break
    # exactness: if any table action outside the kept ones now improves on the
    # solution, re-solve over every table action plus all the candidates
    current = [column_actions(blocks[i], pols[i]) for i in range(nv)]
    for i in range(nv):
        q_full = base[i].q(values[i], options)
        cur = np.concatenate([b.q(values[i], options) for b in blocks[i]], axis=1)[np.arange(S), pols[i]]
        if np.any(q_full.min(axis=1) < cur - 1e-12 * np.maximum(1.0, np.abs(cur))):
            full = [base[i]] + blocks[i][1:]
            start = np.argmin(np.concatenate([b.q(values[i], options) for b in full], axis=1), axis=1)
            values[i], pol, it = block_policy_iteration(full, options, start)
            iters[i] += it
            current[i] = column_actions(full, pol)
    return [(values[i], current[i], {"refine_iterations": int(iters[i]), "refine_candidates": int(evaluated[i])})
            for i in range(nv)]
