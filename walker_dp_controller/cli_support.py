"""What the ``walker_dp`` subcommands share: the user-facing error, exit codes,
loading a shipped or given policy library, and writing a generated report.

It sits below :mod:`walker_dp_controller.cli` and the analysis modules, so
that they can use it without importing each other.
"""
from __future__ import annotations

from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


class CliError(Exception):
    """A user-facing error: printed as ``walker_dp: error: ...`` with a non-zero exit."""

    def __init__(self, message, code=EXIT_BAD_INPUT):
        super().__init__(message)
        self.code = code


def check_model(name: str):
    """The registered walker ``name``, or a CliError naming the choices."""
    from walker_sim import walkers
    try:
        return walkers.get(name)
    except ValueError:
        raise CliError(f"model {name!r} is not available in this build; use --model "
                       f"{' or '.join(walkers.names())}") from None


def load_library(model: str, policies=None):
    """The policy library of ``model``: from ``policies`` (a folder) or the shipped one."""
    from .paths import default_policy_dir
    from .policy import PolicyFileError, PolicyLibrary
    check_model(model)
    directory = Path(policies) if policies else default_policy_dir(model)
    try:
        return PolicyLibrary.load(directory)
    except PolicyFileError as e:
        raise CliError(f"cannot load policies: {e}", EXIT_FAILED) from None


def write_report(out: Path, text: str, figures=()) -> int:
    """Write a generated markdown report and say what was written (its figures first)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    for w in figures:
        print(f"wrote {w}")
    print(f"wrote {out}")
    return 0
