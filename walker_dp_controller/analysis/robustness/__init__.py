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
from ...paths import default_policy_dir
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


def set_name(model: str, policies) -> str:
    """The label of a policy set in a comparison: its folder's name (the shipped one's without ``policies``)."""
    return Path(policies or default_policy_dir(model)).resolve().name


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
    ``quick``, ``no_sim_check``, ``quiet`` and ``compare_policies`` (None, or
    a second policy folder: every controller runs on both sets, labelled
    ``<controller>@<folder name>``, side by side in one report).  Bad input
    raises CliError.
    """
    metrics = metrics_module(args.model)
    kinds = _controllers(args.model, metrics, args.controllers)
    lib = load_library(args.model, args.policies)
    spec = metrics.Spec.quick() if args.quick else metrics.Spec()
    if args.no_sim_check:
        spec = spec.without_sim_check()
    compare = getattr(args, "compare_policies", None)
    stem = report_stem(args.model)
    if compare is not None:   # its own report and figure names: robustness_<second set>
        stem = f"{stem}_{set_name(args.model, compare)}"
    out = Path(args.out) if args.out is not None else (default_out(args.model) if compare is None
                                                       else Path("docs") / f"{stem}.md")
    t0 = time.perf_counter()

    def progress(kind, v):
        if not args.quiet:
            at = "" if v is None else f" v={v:g}"     # the torso loop batches every policy at once
            print(f"  {kind}{at} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    if compare is None:
        results = metrics.evaluate_laws(controller_laws(lib, kinds), lib.policies, spec, progress=progress)
    else:
        results = {}
        sets = [(args.policies, lib), (compare, load_library(args.model, compare))]
        names = [set_name(args.model, d) for d, _ in sets]
        if names[0] == names[1]:
            raise CliError(f"--compare-policies names the same set as --policies ({names[0]}); give another folder")
        if len(sets[1][1].policies) != len(lib.policies):
            raise CliError(f"--compare-policies: {names[1]} has {len(sets[1][1].policies)} policies, "
                           f"{names[0]} {len(lib.policies)}; the report pairs them by design velocity")
        for name, (_, library) in zip(names, sets):
            got = metrics.evaluate_laws(controller_laws(library, kinds), library.policies, spec, progress=progress)
            results.update({f"{k}@{name}": r for k, r in got.items()})
    written = metrics.write_figures(results, spec, out.parent / "figures", stem)
    first = args.policies or f"policies/{check_model(args.model).policy_dir}"
    command = (f"walker_dp robustness --model {args.model}"
               + ("" if kinds == list(metrics.CONTROLLERS) else f" --controllers {','.join(kinds)}")
               + ("" if compare is None else f" --policies {first} --compare-policies {compare}")
               + (" --quick" if args.quick else ""))
    text = metrics.format_report(results, spec, time.perf_counter() - t0, command, stem)
    return write_report(out, text, written)
