"""Walker models: one module per walker, shared by the simulator and the DP solver."""
from . import planar, roll, torso

MODELS = {"planar": planar, "torso": torso, "roll": roll}


def get_model(name: str):
    """Return the model module for ``name`` or raise ValueError naming the choices."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}") from None
