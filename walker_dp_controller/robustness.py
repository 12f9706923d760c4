# TEMP-SHIM: remove when importers are updated
"""Moved: the planar walker's robustness metrics are :mod:`walker_dp_controller.analysis.robustness.planar`."""
from .analysis.robustness.planar import *  # noqa: F401,F403
from .analysis.robustness.planar import _actions, _fmt_intervals, _seeded, _sim_checks  # noqa: F401
from .cli_support import CliError


def cmd_robustness(args) -> int:
    """``walker_dp robustness --model planar``: now :func:`walker_dp_controller.analysis.robustness.run_command`."""
    from .analysis.robustness import run_command
    if args.model != "planar":
        raise CliError(f"this report is the planar walker's (got --model {args.model}); "
                       "walker_dp robustness dispatches the others")
    return run_command(args)
