"""The registry of walkers: one line per walker, read by every tool.

A *walker* is what a user names with ``--model`` / ``model:=``: a policy set
designed by the DP for one simulated body.  Each entry binds

* ``body``: the simulated model (``walker_sim model:=``), a module of
  :mod:`walker_sim.models` holding the params dataclass, the hybrid
  dynamics, the vectorised step map and the 1 ms simulator hooks;
* ``problem``: the DP problem module (grids, cost terms, design, equilibrium)
  in :mod:`walker_dp_controller.problems`;
* the names of the Poincare state and of the actions (the step-map contract);
* ``policy_dir``: the shipped policy folder under ``policies/``.

Modules are named by dotted path and imported on first use.  The problem
module is only *named* here: :func:`walker_dp_controller.problems.module_of`
imports it, so nothing in :mod:`walker_sim` imports the controller package.  Several walkers may share a body:
``torso-vertical`` is the ``torso`` body with the torso target held at 0.

Adding a walker is a model file, a problem file and one :class:`Walker` line
in :data:`WALKERS` (see ``docs/architecture.md``).
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from types import ModuleType


@dataclass(frozen=True)
class RosFields:
    """The ROS names of one simulated body's entries (``docs/ros_interface.md``).

    The defaults are the planar walker's.  What the body can do (standing,
    terrain, the attribute of its TOP state) is its simulator hooks' to say.
    """

    hip_joints: tuple = ("stance_pitch", "hip_pitch", "hip_x", "hip_z")   # hip_state entries
    top_joints: tuple = ("stance_pitch", "step_index")                      # top entries
    command_extras: tuple = ()     # step_command entries taken beyond hip_pitch and the torque
    status_extras: tuple = ()      # (status key, simulator attribute) pairs, printed %.6f
    initial: tuple = ()            # walker_sim parameters of the TOP 0 state beyond the pitch rate


_ROS_PLANAR = RosFields()
_ROS_TORSO = RosFields(hip_joints=RosFields.hip_joints + ("torso_pitch",),
                       top_joints=RosFields.top_joints + ("torso_pitch",),
                       command_extras=("torso_pitch",),
                       status_extras=(("torso_target", "torso_target"), ("torso_pitch", "psi")))
_ROS_ROLL = RosFields(hip_joints=RosFields.hip_joints + ("stance_roll", "hip_roll", "hip_y"),
                      top_joints=RosFields.top_joints + ("stance_roll",),
                      command_extras=("hip_roll",),
                      status_extras=(("step_roll", "step_roll"), ("stance_roll", "phi"),
                                     ("stance_roll_rate", "rho")),
                      initial=("initial_roll", "initial_roll_rate"))
_ROS_LEG_MASS = RosFields(top_joints=RosFields.top_joints + ("hip_pitch",))


@dataclass(frozen=True)
class Walker:
    """One registered walker (policy set) and where its pieces live."""

    name: str                 # CLI / parameter name, e.g. 'torso-vertical'
    body: str                 # simulated model name (walker_sim model:=), e.g. 'torso'
    model: str                # dotted module path of the model
    problem: str              # dotted module path of the DP problem
    state_names: tuple        # Poincare state at TOP, in table order
    action_names: tuple       # actions, in table order
    policy_dir: str           # folder under policies/
    summary: str              # one line for --help texts
    ros: RosFields = RosFields()   # the ROS nodes' per-body fields (one constant per body)
    hooks: str = "HOOKS"      # the model module's 1 ms simulator hooks class (walker_sim.simulator)

    def model_module(self) -> ModuleType:
        """The model module (params, dynamics, step map, simulator hooks)."""
        return importlib.import_module(self.model)


_STATE_PLANAR = ("pitch_rate",)
_STATE_TORSO = ("pitch_rate", "torso_angle")
_STATE_ROLL = ("pitch_rate", "roll", "roll_rate")
_STATE_LEG_MASS = ("pitch_rate", "swing_angle", "swing_rate")

#: Every walker, in the order tools list them.
WALKERS: dict[str, Walker] = {w.name: w for w in (
    Walker("planar", "planar", "walker_sim.models.planar", "walker_dp_controller.problems.planar",
           _STATE_PLANAR, ("step_angle", "ankle_torque"), "planar",
           "planar compass gait (paper Section III)", ros=_ROS_PLANAR),
    Walker("torso", "torso", "walker_sim.models.torso", "walker_dp_controller.problems.torso",
           _STATE_TORSO, ("step_angle", "ankle_torque", "torso_target"), "torso",
           "planar walker with a torso, torso target used (Section V)", ros=_ROS_TORSO),
    Walker("torso-vertical", "torso", "walker_sim.models.torso", "walker_dp_controller.problems.torso",
           _STATE_TORSO, ("step_angle", "ankle_torque", "torso_target"), "torso_vertical",
           "walker with a torso held vertical (Fig. 10's comparison)", ros=_ROS_TORSO),
    Walker("roll", "roll", "walker_sim.models.roll", "walker_dp_controller.problems.roll",
           _STATE_ROLL, ("step_angle", "step_roll", "ankle_torque"), "roll",
           "3D compass gait with roll (Section IV)", ros=_ROS_ROLL),
    Walker("leg_mass", "leg_mass", "walker_sim.models.leg_mass", "walker_dp_controller.problems.leg_mass",
           _STATE_LEG_MASS, ("step_angle", "ankle_torque"), "leg_mass",
           "planar compass gait with leg masses and a hip servo", ros=_ROS_LEG_MASS),
)}


def names() -> tuple:
    """Every walker name (policy sets, ``--model`` choices)."""
    return tuple(WALKERS)


def bodies() -> tuple:
    """The simulated bodies (``walker_sim model:=`` choices), in registry order."""
    return tuple(dict.fromkeys(w.body for w in WALKERS.values()))


def get(name: str) -> Walker:
    """The walker named ``name``; ValueError naming the choices otherwise."""
    try:
        return WALKERS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(WALKERS)}") from None


def body_of(name: str) -> str:
    """The simulated body a policy set drives (``torso-vertical`` -> ``torso``)."""
    return get(name).body


def ros_fields(body: str) -> RosFields:
    """The ROS fields of a simulated body; ValueError naming the bodies otherwise."""
    for w in WALKERS.values():
        if w.body == body:
            return w.ros
    raise ValueError(f"unknown model {body!r}; choose one of: {', '.join(bodies())}")


def walkers_of_body(body: str) -> tuple:
    """The walkers (policy sets) that run on one simulated body."""
    return tuple(w.name for w in WALKERS.values() if w.body == body)
