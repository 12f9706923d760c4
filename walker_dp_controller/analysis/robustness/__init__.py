"""``walker_dp robustness``: basins, pushes, terrain, model mismatch and TOP noise of every policy.

One scaffold (:mod:`.core`: spec, threshold scans, 1 ms loops, report
writer, figures) and one metrics module per simulated body, found through
the registry: walker ``name`` runs on body ``walkers.body_of(name)``, whose
metrics are :mod:`walker_dp_controller.analysis.robustness.<body>`
(:mod:`.planar`, :mod:`.torso`, :mod:`.roll`), unless the walker's problem
module names generic metrics in ``ROBUSTNESS`` (:mod:`.stepmap`: any walker
with a step map, e.g. the walker with leg mass).  Walkers sharing a body share
its metrics and differ by their policy folder (``torso-vertical``: the torso
metrics on ``policies/torso_vertical``, its own report and figure names).

A metrics module provides ``CONTROLLERS`` (the control laws its report
compares by default; every walker takes any subset of
:data:`walker_dp_controller.control_laws.CONTROLLER_TYPES`), ``Spec`` (a
:class:`.core.SpecBase` dataclass), ``evaluate_laws(laws, tables, spec,
progress=...)`` (``laws``: {controller: [law per policy]} of
:func:`.core.controller_laws`, ``tables``: the library's policies; returns
{controller: [result per policy]}), ``REPORT_STEM`` (the report's file stem
and figure prefix, a format string of the walker's ``policy_dir``),
``format_report(results, spec, seconds, command, stem)`` and
``write_figures(results, spec, out_dir, stem)``.
"""
from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path
from types import ModuleType

from ...cli_support import CliError, check_model, load_library, write_report
from ...control_laws import CONTROLLER_TYPES
from .core import controller_laws


def metrics_module(model: str) -> ModuleType:
    """The robustness metrics of walker ``model``; CliError if it has none.

    The problem module's ``ROBUSTNESS`` (a dotted module path, e.g. the
    generic :mod:`.stepmap` metrics on the walker's own step map and 1 ms
    simulator) where it names one, else its body's module here.
    """
    walker = check_model(model)
    from ...problems import module_of
    named = getattr(module_of(model), "ROBUSTNESS", None)
    if named:
        return importlib.import_module(named)
    try:
        return importlib.import_module(f"{__name__}.{walker.body}")
    except ModuleNotFoundError as e:
        if e.name != f"{__name__}.{walker.body}":
            raise
        raise CliError(f"walker_dp robustness has no metrics for the {model} walker "
                       f"(no module {__name__}.{walker.body})") from None


def default_out(model: str) -> Path:
    """Where ``walker_dp robustness --model MODEL`` writes its report by default: ``docs/<stem>.md``."""
    return Path("docs") / f"{report_stem(model)}.md"


def report_stem(model: str) -> str:
    """The report's file stem and figure prefix of walker ``model``."""
    return metrics_module(model).REPORT_STEM.format(policy_dir=check_model(model).policy_dir)


def _controllers(model: str, metrics: ModuleType, given) -> list:
    text = ",".join(metrics.CONTROLLERS) if given is None else given
    kinds = [k.strip() for k in text.split(",") if k.strip()]
    if not kinds or any(k not in CONTROLLER_TYPES for k in kinds) or len(set(kinds)) < len(kinds):
        raise CliError(f"--controllers takes a comma-separated subset of {', '.join(CONTROLLER_TYPES)}; got {text!r}")
    return kinds


def run_command(args) -> int:
    """``walker_dp robustness``: evaluate every policy (and controller), write the report and its figures.

    ``args``: ``model``, ``policies`` (None: the shipped ones), ``out`` (None:
    :func:`default_out`), ``controllers`` (comma-separated controller types;
    None: the walker's ``CONTROLLERS``),
    ``quick``, ``no_sim_check``, ``quiet``.  Bad input raises CliError.
    """
    metrics = metrics_module(args.model)
    kinds = _controllers(args.model, metrics, args.controllers)
    lib = load_library(args.model, args.policies)
    spec = metrics.Spec.quick() if args.quick else metrics.Spec()
    if args.no_sim_check:
        spec = spec.without_sim_check()
    stem = report_stem(args.model)
    out = Path(args.out) if args.out is not None else default_out(args.model)
    t0 = time.perf_counter()

    def progress(kind, v):
        if not args.quiet:
            at = "" if v is None else f" v={v:g}"     # the torso loop batches every policy at once
            print(f"  {kind}{at} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    results = metrics.evaluate_laws(controller_laws(lib, kinds), lib.policies, spec, progress=progress)
    written = metrics.write_figures(results, spec, out.parent / "figures", stem)
    command = (f"walker_dp robustness --model {args.model}"
               + ("" if kinds == list(metrics.CONTROLLERS) else f" --controllers {','.join(kinds)}")
               + (" --quick" if args.quick else ""))
    text = metrics.format_report(results, spec, time.perf_counter() - t0, command, stem)
    return write_report(out, text, written)
