"""Walker models: one module per simulated body, shared by the simulator and the DP solver.

Each holds the body's params dataclass, hybrid dynamics, vectorised step map
and 1 ms simulator hooks (``HOOKS``); the registry (:mod:`walker_sim.walkers`)
names them.
"""
from . import planar, roll, torso  # noqa: F401


def get_model(name: str):
    """The model module of the registry body ``name`` or ValueError naming the choices."""
    from .. import walkers
    for w in walkers.WALKERS.values():
        if w.body == name:
            return w.model_module()
    raise ValueError(f"unknown model {name!r}; choose one of {sorted(walkers.bodies())}")
