"""The robustness scaffold shared by every walker: spec, threshold scans, 1 ms loops, report writer, figures.

A walker's metrics module (:mod:`.planar`, :mod:`.torso`, :mod:`.roll`)
supplies only what differs: its closed loop (which perturbations apply,
which state is scanned), its metrics and its report's sections.  What every
report shares is here:

* :class:`SpecBase`: a report's protocol, a frozen dataclass with
  :meth:`~SpecBase.quick` (its ``QUICK`` overrides), :meth:`~SpecBase.to_dict`
  and the threshold resolution;
* :func:`scan_thresholds`: "the largest value below which everything passed",
  a scan of the whole range then a finer scan of the first failing interval,
  every candidate of every metric batched in one evaluation per stage;
* :func:`run_on_simulator`: the closed loop on a 1 ms simulator (answer at
  each TOP, stop at a fall);
* :func:`terrain_walk`: steps walked before a fall on seeded terrain, per
  amplitude, from a walker's 1 ms closed loop (:class:`TerrainWalk`,
  :meth:`Report.terrain`);
* :func:`controller_laws`: the laws of each controller type for every policy
  (the DP tables or the linear laws, :class:`.control_laws.LawFactory`), which
  every walker's rollouts take in place of a table (:func:`lookup_rows`: many
  laws, one per row), and :meth:`Report.summary`, the report's comparison of
  the controller types;
* :class:`PolicyResult`: the base of a walker's per-policy metrics;
* :class:`Report`: the markdown writer (the generated-by header, sections,
  per-policy tables, findings, the 1 ms cross-check section), the cell
  formats (:func:`ge`, :func:`inward`, :func:`dash`, :func:`intervals`,
  :meth:`Threshold.cell`) and the findings' phrases (:func:`extreme`,
  :func:`most_common`);
* :class:`Figures`: matplotlib set-up and saving, and a per-speed line figure.
"""
from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from walker_sim import perturbations as pert


class SpecBase:
    """Mixin of a report's protocol (a frozen dataclass): the quick variant, a dict, the scan resolution.

    A subclass sets ``QUICK`` (field overrides of the coarse variant used by
    tests and ``--quick``) and ``NO_SIM_CHECK`` (the overrides that skip the
    re-runs on the 1 ms simulator).
    """

    QUICK: dict = {}
    NO_SIM_CHECK: dict = {}

    @classmethod
    def quick(cls):
        return cls(**cls.QUICK)

    def without_sim_check(self):
        return replace(self, **self.NO_SIM_CHECK)

    def to_dict(self) -> dict:
        return asdict(self)

    def resolution(self, span: float) -> float:
        """Threshold resolution over a scan range of length ``span``: one fine-scan step."""
        return abs(span) / (self.scan - 1) / (self.refine - 1)


# --- the closed loop -------------------------------------------------------------

class Loop(NamedTuple):
    """N closed loops run TOP to TOP (:func:`closed_loop`)."""

    states: np.ndarray   # (N, steps + 1, d) TOP states (nan from a fall on)
    alive: np.ndarray    # (N,) bool, no fall
    reason: np.ndarray   # (N,) int8 fall code of the walker's REASONS (0 = none)
    fell_at: np.ndarray  # (N,) step index of the fall (-1 = none)

    @property
    def final(self) -> np.ndarray:
        """(N, d) the last TOP states (nan where fell)."""
        return self.states[:, -1]


def closed_loop(x0, n_steps: int, step: Callable, dead=None) -> Loop:
    """Run N closed loops at once: ``step(k, rows, x) -> (next TOP states, fall codes)`` at step k.

    ``x0`` (N, d) or (N,) initial TOP states.  Only the rows still walking
    are stepped (none left: the loop stops), unless ``dead`` is given: then
    every row is, the fallen ones from the TOP state ``dead`` (the batch
    keeps its shape).  A row falls at the first non-zero code.
    """
    x = np.array(x0, dtype=float)
    n = x.shape[0]
    x = x.reshape(n, -1)
    states = np.full((n, n_steps + 1, x.shape[1]), np.nan)
    states[:, 0] = x
    alive, reason, fell_at = np.ones(n, dtype=bool), np.zeros(n, dtype=np.int8), np.full(n, -1)
    for k in range(n_steps):
        i = np.arange(n) if dead is not None else np.nonzero(alive)[0]
        if i.size == 0:
            break
        nxt, code = step(k, i, x[i] if dead is None else np.where(alive[:, None], x, dead))
        bad = (np.asarray(code) != 0) & alive[i]
        reason[i[bad]], fell_at[i[bad]], alive[i[bad]] = np.asarray(code)[bad], k, False
        x[i] = np.where(alive[i, None], np.reshape(nxt, (i.size, -1)), np.nan)
        states[i, k + 1] = x[i]
    return Loop(states, alive, reason, fell_at)


def run_parts(parts: list, run: Callable, defaults: dict) -> list:
    """One ``run(**columns)`` over the concatenated rows of ``parts`` [{column: rows}], split back per part.

    A part lacking a column of ``defaults`` {column: n -> rows} gets those
    rows.  ``run`` returns a NamedTuple of per-row arrays; one of its type is
    returned per part.
    """
    sizes = [len(p["x0"]) for p in parts]
    r = run(**{k: np.concatenate([p[k] if k in p else fill(n) for p, n in zip(parts, sizes)])
               for k, fill in defaults.items()})
    edges = np.cumsum([0, *sizes])
    return [type(r)(*(a[lo:hi] for a in r)) for lo, hi in zip(edges[:-1], edges[1:])]


def unit_noise(seeds: int, n_steps: int, first: int = 0) -> np.ndarray:
    """Unit-sigma TOP noise (``TopNoise(1, seed)``) of seeds ``first`` .. ``first + seeds - 1``, (seeds, n_steps)."""
    return np.array([pert.TopNoise(1.0, s).samples(n_steps) for s in range(first, first + seeds)])


def holds_speed(alive, rates, x_star, band: float) -> np.ndarray:
    """No fall and the mean of the last 10 TOP rates of ``rates`` (N, steps + 1) within ``band`` (a fraction) of x*."""
    with np.errstate(invalid="ignore"):
        return alive & (np.abs(np.mean(rates[:, -10:], axis=1) - x_star) <= band * x_star)


# --- control laws ----------------------------------------------------------------

def controller_laws(library, controllers) -> dict:
    """{controller type: [the law of each policy of ``library``, in its order]}, for every walker.

    One :class:`walker_dp_controller.control_laws.LawFactory` per type (the
    ``dp`` tables, or the linear laws fitted on the walker's own return map),
    each policy's law at its own equilibrium speed.  A law has ``lookup``,
    ``v`` and ``equilibrium`` like a policy table, so every rollout takes a law.
    """
    from ...control_laws import LawFactory
    out = {}
    for kind in controllers:
        factory = LawFactory(library, kind)
        out[kind] = [factory.law_for(i, pol.equilibrium["forward_speed"]) for i, pol in enumerate(library.policies)]
    return out


def lookup_rows(laws, owner, x) -> dict:
    """The actions of ``laws[owner[i]]`` at the states ``x[i]`` (n, d): {action: (n,)}, one lookup per law."""
    owner = np.asarray(owner, dtype=int).reshape(-1)
    x = np.asarray(x, dtype=float).reshape(owner.size, -1)
    out = {}
    for k in np.unique(owner):
        m = owner == k
        for name, a in laws[k].lookup(x[m]).items():
            out.setdefault(name, np.empty(owner.size))[m] = np.reshape(a, -1)
    return out


class RowLaws(NamedTuple):
    """Many laws as one: row i of a lookup is ``laws[owner[i]]``'s (:func:`lookup_rows`)."""

    laws: list
    owner: np.ndarray

    def lookup(self, x) -> dict:
        return lookup_rows(self.laws, self.owner, x)


def split_by_controller(rows: list, controllers, n: int) -> dict:
    """{controller: its ``n`` rows} of ``rows`` laid out controller by controller."""
    return {k: rows[j * n:(j + 1) * n] for j, k in enumerate(controllers)}


def by_controller(results) -> dict:
    """``results`` as {controller: rows}: a list is the DP tables' (``{"dp": results}``)."""
    return dict(results) if isinstance(results, dict) else {"dp": list(results)}


# --- threshold scans -------------------------------------------------------------

class Scan(NamedTuple):
    """Thresholds of one metric, per row (policy) of a batched scan."""

    value: np.ndarray    # largest value with every scanned value from the start up to it passing
    fail: np.ndarray     # first failing value (nan: nothing failed in the scan range)
    limit: list          # the evaluation's payload at ``value`` (what the run there did)
    failing: list        # the payload at ``fail`` (None where nothing failed)

    def threshold(self, p: int) -> "Threshold":
        """Row ``p`` as a :class:`Threshold` (fails by: the failing payload, ``beyond scan`` if nothing failed)."""
        if math.isnan(self.fail[p]):
            return Threshold(float(self.value[p]), None, "beyond scan")
        return Threshold(float(self.value[p]), float(self.fail[p]), str(self.failing[p]))


class Threshold(NamedTuple):
    """One metric's threshold of one policy."""

    value: float          # largest value with every scanned value up to it passing
    fail: float | None    # first failing value (None: nothing failed in the scan range)
    fails_by: str         # how it fails there: a fall reason, not_recovered, speed_off_band, beyond scan

    def cell(self, fmt: str = ".3f") -> str:
        """``>= value`` where nothing failed, else ``value; fails_by``."""
        return f">= {self.value:{fmt}}" if self.fail is None else f"{self.value:{fmt}}; {self.fails_by}"


def scan_thresholds(ranges: dict, run: Callable, scan: int, refine: int, rows: int = 1,
                    rerun_ends: bool = True) -> dict:
    """Threshold of each metric of ``ranges`` {name: (start, stop)}, for ``rows`` rows (policies) at once.

    ``run({name: values (rows, m)}) -> {name: (ok (rows, m) bool, payload)}``
    evaluates every candidate of every metric in one batch (``payload``: a
    nested list [rows][m] of what each candidate's run did, e.g. how it
    fails; None if the caller needs none).  Stage 1 scans ``scan`` points from start to
    stop; stage 2 ``refine`` points over each row's first failing interval.
    ``rerun_ends``: stage 2 evaluates all ``refine`` points of every metric
    and row; otherwise only the interior points of the metrics that failed,
    the ends being known from stage 1 (and no stage 2 when none failed).
    The value is the last passing point before the first failure: the start
    if the start fails, the stop if nothing fails.
    """
    names = list(ranges)
    vals = {k: np.tile(np.linspace(a, b, scan), (rows, 1)) for k, (a, b) in ranges.items()}
    res1 = run(vals)
    first, fine = {}, {}
    for k in names:
        bad = ~np.asarray(res1[k][0]).reshape(rows, scan)
        i = first[k] = np.where(bad.any(axis=1), bad.argmax(axis=1), -1)   # -1: nothing failed
        a = ranges[k][0]
        lo = np.where(i > 0, vals[k][0, np.maximum(i - 1, 0)], a)
        fine[k] = np.linspace(lo, np.where(i > 0, vals[k][0, np.maximum(i, 0)], a), refine, axis=1)
    redo = [k for k in names if rerun_ends or (first[k] > 0).any()]
    res2 = run({k: fine[k] if rerun_ends else fine[k][:, 1:-1] for k in redo}) if redo else {}
    out = {}
    for k in names:
        i, ok1, pay1 = first[k], np.asarray(res1[k][0]).reshape(rows, scan), _rows(res1[k][1], rows)
        value, fail, limit, failing = np.empty(rows), np.full(rows, np.nan), [None] * rows, [None] * rows
        for p in range(rows):
            if i[p] < 0:
                value[p], limit[p] = ranges[k][1], pay1[p][scan - 1]
                continue
            if i[p] == 0:
                value[p] = fail[p] = ranges[k][0]
                limit[p] = failing[p] = pay1[p][0]
                continue
            ok2, pay2 = np.asarray(res2[k][0]).reshape(rows, -1)[p], _rows(res2[k][1], rows)[p]
            if not rerun_ends:      # the ends: known pass / fail from stage 1
                ok2 = np.concatenate([[ok1[p, i[p] - 1]], ok2, [ok1[p, i[p]]]])
                pay2 = pay2 if res2[k][1] is None else [pay1[p][i[p] - 1], *pay2, pay1[p][i[p]]]
            bad = ~ok2
            j = max(int(bad.argmax()) if bad.any() else refine - 1, 1)
            value[p], fail[p] = fine[k][p, j - 1], fine[k][p, j]
            limit[p], failing[p] = pay2[j - 1], pay2[j]
        out[k] = Scan(value, fail, limit, failing)
    return out


def _rows(payload, rows: int) -> list:
    """A payload as a list of rows (None: rows of Nones)."""
    if payload is None:
        return [defaultdict(type(None))] * rows     # a row of None of any length
    return [list(r) for r in payload]


def threshold(ok_fn: Callable, start: float, stop: float, n_scan: int, n_refine: int):
    """One metric of one policy: ``ok_fn(values) -> bool array``; (value, first failing value or None).

    :func:`scan_thresholds` with each stage one ``ok_fn`` call.
    """
    s = scan_thresholds({"m": (start, stop)}, lambda v: {"m": (ok_fn(v["m"][0]), None)}, n_scan, n_refine)["m"]
    return float(s.value[0]), (None if math.isnan(s.fail[0]) else float(s.fail[0]))


def outward_scan(n: int, ends, points: int, run: Callable) -> tuple:
    """The model-mismatch range of ``n`` laws: from scale 1 out to each of ``ends`` (lo, hi) in
    ``points`` geometric steps ``end ** (k / points)``, each law stopped at its first failure.

    ``run(idx, scale) -> (ok, why)`` walks the laws ``idx`` (still walking) at that scale: ``ok``
    a bool per law, ``why`` a failure text per law (or None).  Returns ([(lo, hi)] the last
    scales walked, [(why below, why above)] of the first failing scale, '' where none failed).
    """
    best = np.ones((n, 2))
    why = [["", ""] for _ in range(n)]
    for side, end in enumerate(ends):
        active = np.arange(n)
        for s in end ** (np.arange(1, points + 1) / points):
            ok, fails = run(active, float(s))
            ok = np.asarray(ok, dtype=bool)
            best[active[ok], side] = s
            for j in np.nonzero(~ok)[0]:
                why[active[j]][side] = fails[j] if fails is not None else ""
            active = active[ok]
            if active.size == 0:
                break
    return [(float(lo), float(hi)) for lo, hi in best], [tuple(w) for w in why]


def intervals(grid, mask) -> list:
    """Contiguous runs of ``mask`` as (lo, hi) pairs of grid values."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if start is not None and (not m or i == len(mask) - 1):
            end = i if m else i - 1
            out.append((float(grid[start]), float(grid[end])))
            start = None
    return out


def most_common(values, skip=None, none: str = "ok") -> str:
    """The most frequent of ``values`` (ties: the first in sorted order); ``skip`` left out (none left: ``none``)."""
    values = np.asarray(values)
    values = values if skip is None else values[values != skip]
    if not values.size:
        return none
    names, counts = np.unique(values, return_counts=True)
    return str(names[np.argmax(counts)])


def bracket(thresholds: dict, factors=(0.97, 1.03)) -> list:
    """[(key, value * factor)] just below and above each positive threshold {key: value} (the 1 ms re-runs)."""
    return [(k, J * f) for k, J in thresholds.items() if J > 0 for f in factors]


# --- the 1 ms simulator ----------------------------------------------------------

def run_on_simulator(sim, answer: Callable, n_steps: int, max_time: float, on_top: Callable,
                     timeout: str = "timeout", check: Callable | None = None) -> str:
    """Closed loop on a 1 ms simulator: ``answer()`` sets the action at each TOP, ``on_top(event)`` records it.

    The caller has answered the first TOP (and scheduled its pushes).  Runs
    until ``sim.step`` reaches ``n_steps`` or a fall; ``check(event)`` may
    declare a fall the simulator does not see (a reason, or '').
    Returns the fall reason ('' when all steps were walked; ``timeout`` when
    no TOP came within ``max_time`` s).
    """
    while sim.step < n_steps:
        ev = sim.run_to_top(max_time)
        why = check(ev) if check else ""
        if why:
            return why
        if ev is None or ev.kind == "fall":
            return sim.fall_reason or timeout
        on_top(ev)
        if sim.step < n_steps:
            answer()
    return ""


# --- seeded terrain on the 1 ms simulator -----------------------------------------

class TerrainWalk(NamedTuple):
    """Steps walked before a fall on seeded random terrain, per amplitude (one policy)."""

    amplitudes: tuple    # m, ascending (Terrain.random(a, seed), each step's height change in [-a, a])
    seeds: int           # seeds 0 .. seeds - 1 at each amplitude
    n_steps: int         # steps asked for (walked = no fall in them)
    steps: tuple         # per amplitude: fewest steps walked over the seeds (None: not run, a smaller one fell)
    reasons: tuple       # per amplitude: the fall reason of the (first) seed walking the fewest steps ('' none)

    @property
    def walked(self) -> float:
        """Largest amplitude (m) walked ``n_steps`` on every seed, every smaller one too (0.0: none)."""
        best = 0.0
        for a, k in zip(self.amplitudes, self.steps):
            if k != self.n_steps:
                break
            best = a
        return best

    def cell(self, i: int) -> str:
        """Amplitude ``i``'s cell: ``N`` walked, ``k; reason`` (fewest steps, how), ``-`` not run."""
        k = self.steps[i]
        return "-" if k is None else (f"{k}" if k == self.n_steps else f"{k}; {self.reasons[i]}")


def terrain_walk(walk: Callable, amplitudes, seeds: int, n_steps: int) -> TerrainWalk:
    """:class:`TerrainWalk` of ``walk(terrain, n_steps) -> (steps walked, fall reason or '')``.

    ``walk`` is a walker's closed loop on its 1 ms simulator given the
    terrain (:func:`run_on_simulator`).  Amplitudes are run in ascending
    order; after the first at which a seed fell, the larger ones are not run.
    """
    amps = tuple(sorted(float(a) for a in amplitudes))
    steps, reasons, stop = [], [], False
    for a in amps:
        if stop:
            steps.append(None)
            reasons.append("")
            continue
        k, why = min((walk(pert.Terrain.random(a, seed), n_steps) for seed in range(seeds)), key=lambda r: r[0])
        steps.append(k)
        reasons.append(why)
        stop = k < n_steps
    return TerrainWalk(amps, int(seeds), int(n_steps), tuple(steps), tuple(reasons))


# --- the report ------------------------------------------------------------------

@dataclass
class PolicyResult:
    """The metrics of one policy (a walker's subclass adds its own): the columns every report starts with."""

    v: float
    forward_speed: float          # m/s at the equilibrium
    sim_checks: list = field(default_factory=list, kw_only=True)   # (label, step map ok, simulator ok)
    terrain_walk: TerrainWalk | None = field(default=None, kw_only=True)   # seeded terrain (:func:`terrain_walk`)


def ge(value, scan_end, fmt: str = ".3f") -> str:
    """``>= value`` where the threshold is the end of its scan (nothing failed up to it)."""
    return f">= {value:{fmt}}" if abs(value - scan_end) < 1e-12 else f"{value:{fmt}}"


def inward(lo: float, hi: float, digits: int = 2) -> str:
    """``lo-hi`` rounded inwards (lo up, hi down), so a printed end was walked, not failed."""
    k = 10 ** digits
    return f"{math.ceil(lo * k - 1e-9) / k:.{digits}f}-{math.floor(hi * k + 1e-9) / k:.{digits}f}"


def dash(x, fmt: str = ".3f") -> str:
    """``x`` formatted, ``-`` where it is not finite."""
    return f"{x:{fmt}}" if math.isfinite(x) else "-"


def ok_word(ok) -> str:
    return "ok" if ok else "fails"


def extreme(rows, value: Callable, fn: Callable = min, fmt: str = ".3f", end: Callable | None = None,
            unit: str = "") -> str:
    """``value(r)`` at the row where it is least (``fn=max``: greatest), and that row's v: ``0.123 (v = 5)``.

    ``>= `` in front where ``end(r)`` (nothing failed up to the end of the scan); ``unit`` after the value.
    """
    r = fn(rows, key=value)
    return f"{'>= ' if end is not None and end(r) else ''}{value(r):{fmt}}{unit} (v = {r.v:g})"


#: How a report names each controller type (:data:`walker_dp_controller.control_laws.CONTROLLER_TYPES`).
CONTROLLER_NAMES = {"dp": "`dp` = the shipped DP tables (the paper)",
                    "gain_scheduled": "`gain_scheduled` = linear laws fitted to the tables at each equilibrium",
                    "lqr": "`lqr` = discrete LQR on the linearised return map"}


class Report:
    """A markdown report being written: lines, per-policy tables and the 1 ms cross-check section."""

    def __init__(self):
        self.lines: list = []

    def add(self, *lines: str):
        self.lines.extend(lines)

    @staticmethod
    def generated(command: str, seconds: float) -> str:
        return f"Generated by `{command}` in {seconds:.0f} s"

    def section(self, title: str, *notes: str):
        """``## title``, then each non-empty note as a paragraph."""
        self.add(f"## {title}", "", *(line for note in notes if note for line in (note, "")))

    def findings(self, lines, title: str = "Findings"):
        """The ``## Findings`` section: one bullet per line."""
        self.section(title)
        self.add(*(f"* {s}" for s in lines), "")

    def table(self, header: str, align: str, rows):
        """``| header |`` then the ``align`` row, one line per row of cells (strings) and a blank line."""
        self.add(f"| {header} |", align)
        self.add(*(f"| {' | '.join(cells)} |" for cells in rows), "")

    def policy_table(self, results, cols, cells: Callable, align: str):
        """One row per policy: v, speed (m/s), then ``cols``: ``cells(i, result)``, aligned by ``align``."""
        self.table("v | speed (m/s) | " + " | ".join(cols), "|---:|---:|" + align,
                   ([f"{r.v:g}", f"{r.forward_speed:.3f}", *cells(i, r)] for i, r in enumerate(results)))

    def summary(self, results: dict, columns, *notes, title: str = "Summary (over all speeds)"):
        """The per-controller comparison: a section of one row per controller of ``results`` {controller: rows}.

        ``columns`` [(header, align, cell(rows) -> str)]: each column's cell
        over that controller's rows (one per policy).
        """
        self.section(title, *notes)
        self.table("controller | " + " | ".join(h for h, _, _ in columns), "|---|" + "".join(a for _, a, _ in columns),
                   ([k, *(cell(rs) for _, _, cell in columns)] for k, rs in results.items()))

    @staticmethod
    def controllers_text(kinds) -> str:
        """The sentence naming the controller types ``kinds`` a report compares."""
        def name(k):   # "dp", or "dp@planar_terrain": a controller on a named policy set (a comparison)
            kind, _, where = k.partition("@")
            if not where:
                return CONTROLLER_NAMES[kind]
            what = CONTROLLER_NAMES[kind].split(" = ", 1)[1].replace("the shipped DP tables (the paper)",
                                                                     "the DP tables")
            return f"`{k}` = {what} of the set `{where}`"
        return ("Controllers: " + ", ".join(name(k) for k in kinds)
                + " (`walker_dp_controller/control_laws.py`, `linear_laws.py`).")

    @staticmethod
    def controller_title(title: str, controller: str, compared: bool) -> str:
        """A section's title, with `` (`controller`)`` after it where the report compares controllers."""
        return f"{title} (`{controller}`)" if compared else title

    def cross_check(self, checks, intro: Callable, limit: int | None = None, gap: bool = False,
                    title: str = "Cross-check on the 1 ms simulator"):
        """The 1 ms simulator section: ``checks`` [(who, (label, step map ok, simulator ok))].

        ``intro(agree, total)`` is its paragraph; then each disagreement (the
        first ``limit``), after a blank line if ``gap``.
        """
        if not checks:
            return
        agree = sum(c[1] == c[2] for _, c in checks)
        self.add(f"## {title}", "", intro(agree, len(checks)))
        if gap:
            self.add("")
        self.add(*(f"* disagreement: {who} {c[0]}: step map {ok_word(c[1])}, simulator {ok_word(c[2])}"
                   for who, c in [(w, c) for w, c in checks if c[1] != c[2]][:limit]))
        if not gap:
            self.add("")

    def terrain(self, results, title: str = "Seeded random terrain"):
        """The terrain section: per policy, steps walked before a fall at each amplitude (``r.terrain_walk``).

        Nothing when no result has a :class:`TerrainWalk`.
        """
        rows = [r for r in results if getattr(r, "terrain_walk", None) is not None]
        if not rows:
            return
        t = rows[0].terrain_walk
        seeds = "seed 0" if t.seeds == 1 else f"seeds 0-{t.seeds - 1}"
        self.section(title, (
            f"Closed loop on the 1 ms simulator from x*, on `Terrain.random(a, seed)` (each step's foothold "
            f"height change uniform in [-a, a] m; {seeds}), for {t.n_steps} steps. A cell: the "
            f"fewest steps walked over the seeds, `{t.n_steps}` = every seed walked them, else with the fall "
            "reason of the seed that walked them; `-` = not run (a smaller amplitude already fell). *Walked*: the largest "
            f"amplitude walked {t.n_steps} steps on every seed, with every smaller one (`>=`: the largest "
            "amplitude run)."))
        self.policy_table(rows, [f"a = {a * 1000:g} mm" for a in t.amplitudes] + ["walked (mm)"],
                          lambda i, r: [r.terrain_walk.cell(j) for j in range(len(t.amplitudes))]
                          + [(">= " if r.terrain_walk.steps[-1] == t.n_steps else "")
                             + f"{r.terrain_walk.walked * 1000:g}"], "---:|" * (len(t.amplitudes) + 1))

    def text(self, strip: bool = False) -> str:
        text = "\n".join(self.lines)
        return (text.rstrip() if strip else text) + "\n"


# --- figures ---------------------------------------------------------------------

class Figures:
    """Figures of one report into ``out_dir``: matplotlib (Agg) and the list of files written."""

    def __init__(self, out_dir):
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        self.plt = plt
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.written: list = []

    def save(self, fig, name: str, dpi: int = 110, layout: bool = True):
        if layout:
            fig.tight_layout()
        self.written.append(self.out_dir / name)
        fig.savefig(self.written[-1], dpi=dpi)
        self.plt.close(fig)

    def lines(self, name: str, ylabel: str, title: str, series, extra=None, xlabel: str =
              "equilibrium forward speed (m/s)"):
        """One figure of ``series`` [(x, y, style, label, color or None)] against speed; ``extra(ax)`` draws more."""
        fig, ax = self.plt.subplots(figsize=(7, 4.5))
        for x, y, style, label, color in series:
            ax.plot(x, y, style, label=label, **({} if color is None else {"color": color}))
        if extra:
            extra(ax)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        self.save(fig, name)

    def mismatch(self, name: str, title: str, rows):
        """The three model-mismatch panels against speed: ``rows`` of (speeds, mass ranges, leg-length
        ranges, torque-limit scales, label, color), a range (lo, hi) per speed drawn as a band."""
        fig, axes = self.plt.subplots(1, 3, figsize=(13, 4.2))
        for s, mass, leg, torque, label, c in rows:
            axes[0].fill_between(s, *zip(*mass), color=c, alpha=0.25, label=label)
            axes[1].fill_between(s, *zip(*leg), color=c, alpha=0.25, label=label)
            axes[2].plot(s, torque, "o-", color=c, label=label)
        for ax, t in zip(axes, ("mass scale tolerated", "leg-length scale tolerated",
                                "smallest torque-limit scale tolerated")):
            ax.set_title(t, fontsize=10)
            ax.set_xlabel("equilibrium forward speed (m/s)")
            ax.axhline(1.0, color="k", lw=0.5)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        fig.suptitle(title, fontsize=10)
        self.save(fig, name)
