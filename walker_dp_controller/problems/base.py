"""The DP problem interface: what every walker's problem module provides.

A *problem* binds one walker model of :mod:`walker_sim.models` (the code the
simulator runs) to the DP machinery of :mod:`walker_dp_controller.dp`.  It is
a frozen dataclass deriving from :class:`Problem`:

===================  ==========================================================
member               meaning
===================  ==========================================================
``params``           the model's frozen params dataclass (SI units)
``grid``             the grid spec: ``state_grid(params)``, ``to_dict()``,
                     ``axis_fields`` (state/action name -> the field that sets
                     its resolution; see :func:`refine_grid`)
``weights``          :class:`~walker_dp_controller.dp.costs.CostWeights`
``model``            the walker name written into the policy files
``state_names``      Poincare state at TOP, in table order
``action_names``     actions, in table order
``build_table()``    the :class:`~walker_dp_controller.dp.solver.TransitionTable`
``equilibrium(pol)`` closed-loop fixed point of one policy (a dict, planar keys
                     ``top_pitch_rate``, ``step_angle``, ``ankle_torque``,
                     ``step_time``, ``forward_speed`` plus the walker's own)
===================  ==========================================================

The linear laws and the speed blend (:mod:`walker_dp_controller.linear_laws`,
:mod:`walker_dp_controller.control_laws`) use four more hooks, with defaults
here: :meth:`Problem.return_step` (the model's step map on state and action
arrays), :meth:`Problem.fixed_point` (an equilibrium's TOP state and
actions), :meth:`Problem.action_ranges` (the DP's action grid) and
:meth:`Problem.equilibrium_near` (an equilibrium from a nearby one's guess).

and the hooks with defaults here: the cost of equations (3)-(5)
(:meth:`Problem.cost_terms`, :meth:`Problem.cost`), the policy metadata, the
solver workers, a refinement of the solved actions and the batched equilibria
of a library.  The design pipeline (:mod:`walker_dp_controller.design`) uses
nothing else.

The problem *module* (``walker_dp_controller.problems.<walker>``, named by the
registry :mod:`walker_sim.walkers`) adds, at module level, what the
``walker_dp`` command line dispatches to:

===========================  ==================================================
name                         meaning
===========================  ==================================================
``problem(name, **kw)``      the Problem of a registered walker name
``VELOCITIES``               the design velocities (m/s) of the shipped set
``STATE_NAMES``              ``walker_dp stepmap --state`` names
``ACTION_NAMES``             ``walker_dp stepmap --action`` names
``stepmap_json(st, ac)``     one TOP-to-TOP step as the ``stepmap`` JSON object
``equilibrium_row(pol)``     one ``walker_dp equilibria --json`` object
``format_equilibria(rows,    the plain-text table of those rows
model)``
``CLOSED_LOOP``              optional: the hooks of the offline closed loop
                             (:class:`walker_dp_controller.closed_loop.Loop`)
``ANALYSIS``                 dotted path of the figures/claims module (None: none yet)
                             (``plot(args)``, optionally ``claims(args)``)
``grid_from_args(args)``     optional: a grid spec from ``walker_dp solve``'s
                             grid options
``check_stepmap_input``      optional: raise ValueError on out-of-range input
===========================  ==================================================
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from walker_sim import walkers
from ..dp import costs
from ..dp.parallel import default_workers, fork_map
from ..dp.refine import refine_policies

# The paper's design velocities (m/s), Section III.
PAPER_VELOCITIES = (0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0)

#: The planar keys every equilibrium row starts with (after ``v``).
PLANAR_KEYS = ("top_pitch_rate", "step_angle", "ankle_torque", "step_time", "forward_speed")


def axis(lo, hi, step):
    """lo, lo + step, ... up to hi (never beyond it)."""
    n = int(np.floor((hi - lo) / step + 1e-9))
    return np.round(lo + step * np.arange(n + 1), 10)


def sym_axis(half, step):
    """-half..half in steps of ``step`` (symmetric about 0, 0 included)."""
    n = int(round(half / step))
    return np.round(np.arange(-n, n + 1) * step, 10)


def action_limits(name: str, p) -> tuple:
    """(lo, hi) that the simulator accepts for action ``name`` under params ``p``.

    The step angle stays strictly inside (0, max_step_angle); interpolated
    lookups can overshoot a limit by one ulp, which the simulator refuses.
    """
    if name == "step_angle":
        return 1e-9, p.max_step_angle - 1e-9
    limit = {"ankle_torque": "max_ankle_torque", "torso_target": "max_torso_angle",
             "step_roll": "max_step_roll"}[name]
    return -getattr(p, limit), getattr(p, limit)


def clip_actions(names, values, p) -> tuple:
    """Actions (scalars or arrays, in ``names`` order) clipped to :func:`action_limits`."""
    out = []
    for n, x in zip(names, values):
        lo, hi = action_limits(n, p)
        out.append(min(max(float(x), lo), hi) if np.ndim(x) == 0 else np.clip(x, lo, hi))
    return tuple(out)


def planar_row(policy) -> dict:
    """``v`` and the planar equilibrium keys of one policy (the start of every equilibria row)."""
    e = policy.equilibrium
    row = {"v": policy.v}
    row.update({k: float(e[k]) for k in PLANAR_KEYS})
    return row


#: (header, row key, width, decimals) of the equilibria table columns every walker shows.
V_COLUMNS = (("v", "v", 6, 2), ("TOP rate", "top_pitch_rate", 9, 3))
STEP_COLUMN, TORQUE_COLUMN = ("step", "step_angle", 6, 3), ("torque", "ankle_torque", 7, 3)
TIME_SPEED_COLUMNS = (("T", "step_time", 6, 3), ("speed", "forward_speed", 6, 3))


def format_rows(rows, columns) -> str:
    """Plain-text table of ``rows`` (dicts): ``columns`` are (header, key, width, decimals), right-aligned."""
    lines = [" ".join(f"{head:>{width}}" for head, _, width, _ in columns)]
    lines += [" ".join(f"{r[key]:{width}.{dec}f}" for _, key, width, dec in columns) for r in rows]
    return "\n".join(lines)


def check_limits(limits, step_angle: float, max_step_angle: float) -> None:
    """ValueError naming the first out-of-range value: ``limits`` are (name, value, lo, hi, unit)
    closed ranges (1e-12 slack); the step angle's range (0, max) is open."""
    for name, x, lo, hi, unit in limits:
        if not lo - 1e-12 <= x <= hi + 1e-12:
            raise ValueError(f"{name} = {x} is outside [{lo}, {hi}] {unit}")
    if not 0.0 < step_angle < max_step_angle:
        raise ValueError(f"step_angle = {step_angle} is outside (0, {max_step_angle}) rad")


def step_json(model, names, state: dict, action: dict, params, extra=()) -> dict:
    """The ``walker_dp stepmap`` object of one ``model.step_map`` (``model``: a walker_sim.models module).

    ``names`` (state names, action names) are the step map's arguments in
    order; ``next_state`` has each state name (and each of ``extra``) read
    from the result's ``next_<name>``.  The numbers of a failed step are None.
    """
    state_names, action_names = names
    result = model.step_map(*(state[n] for n in state_names), *(action[n] for n in action_names), params)
    fell = bool(result.fell)

    def num(a):
        return None if fell else float(a)
    return {"next_state": {k: num(getattr(result, "next_" + k)) for k in (*state_names, *extra)},
            "step_time": num(result.step_time), "fell": fell, "reason": model.REASONS[int(result.reason)]}


@dataclass(frozen=True)
class TerrainDesign:
    """The ground a terrain-aware table is designed for: each step's foothold height change
    ``dh`` i.i.d. uniform in [-amplitude, amplitude] (m), the sim's ``Terrain.random(a, mode='steps')``,
    taken in the Bellman update as the ``samples``-point midpoint rule of that distribution.

    A problem with a ``terrain`` field (``supports_terrain_design``) builds its
    table with these disturbances (:func:`walker_dp_controller.dp.solver.build_table`).
    """

    amplitude: float = 0.0   # m
    samples: int = 1

    def __post_init__(self):
        a, k = self.amplitude, self.samples
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a) or a < 0:
            raise ValueError(f"terrain amplitude must be a finite height >= 0 m (e.g. 0.02), got {a!r}")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"terrain samples must be an integer >= 1, got {k!r}")

    def disturbances(self):
        """(height changes (K,), probabilities (K,)) for :func:`~walker_dp_controller.dp.solver.build_table`."""
        from ..dp.solver import midpoint_uniform
        return midpoint_uniform(float(self.amplitude), int(self.samples))

    def to_dict(self) -> dict:
        return {"amplitude": float(self.amplitude), "samples": int(self.samples),
                "distribution": "uniform", "mode": "steps", "quadrature": "midpoint"}


def refine_grid(spec, axis_name: str, k: int):
    """``spec`` (a frozen grid-spec dataclass) with the axis ``axis_name`` made ``k`` times finer.

    The spec's ``axis_fields`` maps each state or action name to the field
    that sets its resolution: an int field is a point count over a fixed
    range (n -> (n - 1) k + 1, every old node kept), a float field a step
    (step -> step / k).  ValueError for an unknown name or k < 1.
    """
    fields = spec.axis_fields
    if axis_name not in fields:
        raise ValueError(f"unknown axis {axis_name!r}; refinable axes: {', '.join(fields)}")
    if int(k) != k or k < 1:
        raise ValueError(f"refinement factor of {axis_name} must be an integer >= 1, got {k}")
    k = int(k)
    field = fields[axis_name]
    old = getattr(spec, field)
    new = (old - 1) * k + 1 if isinstance(old, int) else round(old / k, 12)
    return replace(spec, **{field: new})


class Problem:
    """Base of the walkers' DP problems: the shared cost and design hooks.

    Subclasses are frozen dataclasses with the fields ``params``, ``grid``,
    ``weights`` (and ``model``, ``state_names``, ``action_names``) and
    implement :meth:`build_table` and :meth:`equilibrium`.
    """

    #: Extra metadata entries written into every policy of this walker.
    notes: dict = {}
    #: Whether the torso weight enters the cost (and the metadata's weights).
    uses_torso_weight = False
    #: Whether the problem takes ``terrain=TerrainDesign(...)``: a table over the next foothold's height.
    supports_terrain_design = False

    def build_table(self):
        raise NotImplementedError

    def equilibrium(self, policy) -> dict:
        raise NotImplementedError

    # -- the cost, equations (3)-(5) -----------------------------------------
    def _terms(self, acts: dict, step_time) -> dict:
        """Named, unweighted terms for actions ``acts`` (name -> array) and step times."""
        t = step_time
        with np.errstate(invalid="ignore", divide="ignore"):
            phi = acts["step_angle"]
            swing = costs.swing_term(phi, t)
            if "step_roll" in acts:                     # eq. (4): the lateral swing too
                swing = swing + costs.swing_term(acts["step_roll"], t)
            terms = {"torque": np.broadcast_to(costs.torque_term(acts["ankle_torque"]), np.shape(t)),
                     "swing": swing, "speed": costs.step_speed(phi, t, self.params.leg_length)}
            if "torso_target" in acts:                  # eq. (5)
                terms["torso"] = np.broadcast_to(np.square(acts["torso_target"]), np.shape(t))
        return terms

    def cost_terms(self, table) -> dict:
        """Named, unweighted cost terms for every (state, action) of ``table`` (and sample, if stochastic)."""
        tail = (None,) * (table.step_time.ndim - 2)
        acts = {n: table.actions[(None, slice(None), i, *tail)] for i, n in enumerate(table.action_names)}
        return self._terms(acts, table.step_time)

    def cost_from_actions(self, acts: dict, step_time, v: float):
        """The cost for arrays of actions (name -> array) and step times (nan where a step failed)."""
        return self.cost(self._terms(acts, step_time), v)

    def cost(self, terms: dict, v: float):
        """Weighted sum of the terms for desired velocity ``v`` (m/s)."""
        w = self.weights
        c = (w.torque * terms["torque"] + w.swing * terms["swing"]
             + w.velocity * np.square(terms["speed"] - v))
        if "torso" in terms:
            c = c + w.torso * terms["torso"]
        return c

    # -- the design pipeline's hooks ----------------------------------------
    def refinable_axes(self) -> tuple:
        """The state and action names whose resolution ``refined`` can change (default: the grid's)."""
        return tuple(self.grid.axis_fields)

    def refined(self, refinements) -> "Problem":
        """This problem on a finer grid: ``refinements`` are (axis name, factor k) pairs, applied in turn.

        ValueError naming the valid axes for an unknown one (or one this
        walker does not search, :meth:`refinable_axes`) or k < 1.
        """
        grid, valid = self.grid, self.refinable_axes()
        for name, k in refinements:
            if name not in valid:
                raise ValueError(f"unknown axis {name!r} for {self.model}; refinable axes: {', '.join(valid)}")
            grid = refine_grid(grid, name, k)
        return replace(self, grid=grid)

    def weights_dict(self) -> dict:
        """The weights that enter this walker's cost."""
        if self.uses_torso_weight:
            return self.weights.to_dict()
        w = self.weights
        return {"torque": w.torque, "swing": w.swing, "velocity": w.velocity}

    def metadata(self, options) -> dict:
        """What every policy file of this problem records (besides solver and equilibrium).

        A terrain-aware design (``terrain`` set) adds ``terrain_design``
        (:meth:`TerrainDesign.to_dict`: the amplitude and samples it was designed for).
        """
        terrain = getattr(self, "terrain", None)
        return {"params": self.params.to_dict(), "weights": self.weights_dict(),
                "discount": options.discount, "grid": self.grid.to_dict(),
                "fail_cost": options.fail_cost, **self.notes,
                **({"terrain_design": terrain.to_dict()} if terrain is not None else {})}

    def prepare_table(self, table):
        """The table this problem solves on, from one built (possibly for a sibling walker)."""
        return table

    def solve_workers(self) -> int:
        """Processes for the per-velocity solves (forked, sharing the table)."""
        return 1

    def refine(self, table, velocities, solved, options, workers: int | None = None) -> list:
        """(values, actions (S, n_actions), extra solver info) per velocity.

        With ``grid.refine_levels`` > 0 the coarse-to-fine search of
        :mod:`walker_dp_controller.dp.refine`, the velocities split over
        ``workers`` forked processes (default: the machine's, at most 2);
        otherwise the table's actions.
        """
        if getattr(self.grid, "refine_levels", 0) <= 0:
            return [(V, table.actions[pi], {}) for V, pi in solved]
        n = max(1, min(len(velocities), default_workers() if workers is None else workers))
        parts = [p for p in np.array_split(np.arange(len(velocities)), n) if p.size]
        done = fork_map(_refine_job, parts, (self, table, list(velocities), list(solved), options), n)
        return [r for part in done for r in part]

    def local_search(self) -> tuple:
        """(step, lo, hi) per action of the local search's rounds (step 0: an action held fixed).

        Default: the action grid's spacing and range.
        """
        axes = self.grid.action_axes(self.params)
        step = [float(a[1] - a[0]) if a.size > 1 else 0.0 for a in axes]
        return step, [float(a.min()) for a in axes], [float(a.max()) for a in axes]

    def candidate_steps(self, states, actions, dtype=np.float32):
        """The DP's transitions for per-state candidate actions (the local search's rounds).

        ``states`` (..., n) and ``actions`` (..., m) in table order; returns
        (next states (..., n), step time, failed), failed as the table marks
        it (:meth:`dp_failed`).
        """
        nxt, t, reason = self.step_result(states, actions, dtype=dtype)
        return nxt, t, self.dp_failed(nxt, reason)

    def dp_failed(self, next_state, reason):
        """Where the DP treats a step as a failure (terminal): default, where the model reports one."""
        return reason != 0

    def policy_metadata(self, table, policy_index) -> dict:
        """Extra metadata of one solved policy."""
        return {}

    def equilibria(self, policies, table, solved) -> list:
        """The equilibrium of every policy (``solved``: the (values, index) of each)."""
        return [self.equilibrium(p) for p in policies]

    # -- the linear laws' and the speed blend's hooks --------------------------
    def return_step(self, states, actions):
        """The model's step map on states (..., n) and actions (..., m), both in table order.

        Returns (next states (..., n), step time, fell), read from the
        result's ``next_<state name>``; the walker's own step-map defaults
        (the torso at rest at TOP) hold.
        """
        nxt, t, reason = self.step_result(states, actions)
        return nxt, t, reason != 0

    def step_result(self, states, actions, params=None, dtype=None):
        """:meth:`return_step` with the model's failure reason codes (0 = ok) in place of ``fell``.

        ``params``: the simulated walker (default: the problem's own), e.g. a
        mismatched one (``walker_dp robustness``); ``dtype``: the integration's
        (default: the model's own).
        """
        model = walkers.get(self.model).model_module()
        r = model.step_map(*np.moveaxis(np.asarray(states, dtype=float), -1, 0),
                           *np.moveaxis(np.asarray(actions, dtype=float), -1, 0),
                           self.params if params is None else params,
                           **({} if dtype is None else {"dtype": dtype}))
        return np.stack([getattr(r, "next_" + n) for n in self.state_names], axis=-1), r.step_time, r.reason

    def fixed_point(self, eq: dict) -> tuple:
        """(x*, u*) of an equilibrium dict: its TOP state and actions as arrays, in table order.

        Default: the TOP pitch rate, then ``top_<name>`` of each other state
        (0 where absent: an upright roll) and each action by its name.
        """
        x = [eq["top_pitch_rate"]] + [eq.get("top_" + n, 0.0) for n in self.state_names[1:]]
        return np.array(x, dtype=float), np.array([eq[n] for n in self.action_names], dtype=float)

    def action_ranges(self) -> tuple:
        """(lo, hi) of each action over the DP's action grid; lo == hi: an action the walker holds."""
        return tuple((float(np.min(a)), float(np.max(a))) for a in self.grid.action_axes(self.params))

    def equilibrium_near(self, policy, guess: dict) -> dict:
        """:meth:`equilibrium` of ``policy`` started from ``guess``, a nearby policy's (default: ignored)."""
        return self.equilibrium(policy)


def _refine_job(ctx, which):
    problem, table, velocities, solved, options = ctx
    return refine_policies(problem, table, [velocities[i] for i in which], [solved[i] for i in which], options)
