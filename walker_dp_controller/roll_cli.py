# TEMP-SHIM: remove when importers are updated
"""Removed: ``walker_dp solve|equilibria|stepmap|plot|claims --model roll`` replace it."""


def load_library(directory=None):
    """The roll policy library (default: the shipped one); use cli_support.load_library("roll", ...)."""
    from .cli_support import load_library as load
    return load("roll", directory)
