"""The walker topics' message layouts, translated to and from plain Python values.

No rclpy here: the nodes turn messages into the values these functions take
and back, so the translation is tested without ROS.  All of ``hip_state``,
``top`` and ``step_command`` are ``sensor_msgs/JointState`` messages whose
entries are looked up by name (see ``docs/ros_interface.md``).

``hip_state`` and ``/clock`` go out every millisecond of sim time, so they are
published as pre-serialised CDR bytes (:class:`JointStateCdr`,
:func:`clock_cdr`): a fixed template in which only the stamp and the values
change.  The bytes are exactly what rosbag2 and the ``rosbags`` reader expect
(no trailing bytes, zeroed padding).
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from . import walkers

#: ``hip_state`` entries, in this order: position / velocity / effort
#: stance_pitch: rad / rad/s / applied ankle torque N m;
#: hip_pitch: swing leg relative to stance, rad / rad/s / the hip torque between the legs N m
#: (the hip servo of a walker with leg mass; 0 for massless legs);
#: hip_x: forward hip position m / m/s / 0;  hip_z: hip height m / m/s / 0.
#: The walker with a torso adds torso_pitch: torso angle from vertical rad
#: (+ leaning forward) / rad/s / the torso servo's hip torque on the torso N m.
#: The walker with roll adds stance_roll: stance leg roll rad (+ = hip right of the
#: foot, REP 103) / rad/s / 0; hip_roll: the swing leg's roll hip angle rad / 0 / 0;
#: hip_y: lateral hip position m (+ right) / m/s / 0.
#: ``top`` entries: stance_pitch (position 0, velocity = TOP pitch rate rad/s),
#: step_index (position = step index since start or reset); the walker with a
#: torso adds torso_pitch (position = torso angle at TOP rad, velocity = its rate rad/s),
#: the walker with roll stance_roll (position = roll at TOP rad, velocity = roll rate rad/s),
#: the walker with leg mass hip_pitch (position = swing leg's hip angle at TOP rad, velocity = its rate rad/s).
#: Each body's entries are its registry line's (:class:`walker_sim.walkers.RosFields`).
HIP_STATE_JOINTS = walkers.ros_fields("planar").hip_joints
TOP_JOINTS = walkers.ros_fields("planar").top_joints

#: ``step_command`` entries written by the controller (all carried in
#: ``position`` except the torque, which is ``stance_pitch`` effort).
STEP_COMMAND_JOINTS = ("hip_pitch", "stance_pitch", "hip_roll", "torso_pitch", "step_index")

#: QoS of every walker topic: (history depth, transient local).  All are
#: reliable and keep-last, so that a recorder can get every message; the
#: latched ones (transient local, depth 1) give a late subscriber the latest
#: TOP, status or active policy.
TOPIC_QOS = {
    "hip_state": (20000, False),
    "/clock": (20000, False),
    "top": (100, True),
    "status": (100, True),
    "markers": (1000, False),
    "step_command": (100, False),
    "cmd_vel": (10, False),
    "active_policy": (1, True),
    "stand_law": (1, True),
    "perturbations": (100, True),
    "push": (10, False),
}

_ENCAPSULATION_CDR_LE = b"\x00\x01\x00\x00"
_CLOCK = struct.Struct("<4siI")


def split_ns(stamp_ns: int) -> tuple:
    """(sec, nanosec) of a builtin_interfaces/Time for integer nanoseconds."""
    return divmod(int(stamp_ns), 1_000_000_000)


def join_ns(sec: int, nanosec: int) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(sec) * 1_000_000_000 + int(nanosec)


def clock_cdr(stamp_ns: int) -> bytes:
    """Serialised rosgraph_msgs/Clock for ``stamp_ns`` (CDR little endian)."""
    sec, nsec = split_ns(stamp_ns)
    return _CLOCK.pack(_ENCAPSULATION_CDR_LE, sec, nsec)


class JointStateCdr:
    """Serialised sensor_msgs/JointState with fixed names and frame id.

    Only the stamp and the three value arrays (one value per name each)
    change between messages, so the layout is computed once and every message
    is one ``struct.pack`` call.  CDR alignment counts from the end of the
    4-byte encapsulation header.
    """

    def __init__(self, names, frame_id: str = ""):
        self.names = tuple(names)
        n = len(self.names)
        head = bytearray()               # bytes from frame_id to the first array's length

        def put_u32(v):                  # aligned to 4 in the CDR body, where the stamp took 8
            head.extend(bytes(-(8 + len(head)) % 4) + struct.pack("<I", v))

        def put_str(s):
            raw = s.encode() + b"\x00"
            put_u32(len(raw))
            head.extend(raw)

        put_str(frame_id)
        put_u32(n)
        for name in self.names:
            put_str(name)
        # encapsulation, stamp.sec, stamp.nanosec, the head; then three float64 sequences:
        # length (aligned to 4), then values aligned to 8
        fmt = [f"<4siI{len(head)}s"]
        pos = 8 + len(head)
        for _ in range(3):
            pad4 = (-pos) % 4
            pos += pad4 + 4
            pad8 = (-pos) % 8 if n else 0
            pos += pad8 + 8 * n
            fmt.append(f"{pad4}xI{pad8}x{n}d")
        self._struct = struct.Struct("".join(fmt))
        self._head = bytes(head)
        self._n = n
        self.size = self._struct.size

    def pack(self, stamp_ns: int, position, velocity, effort) -> bytes:
        """The serialised message; each value sequence has one entry per name."""
        sec, nsec = split_ns(stamp_ns)
        n = self._n
        return self._struct.pack(_ENCAPSULATION_CDR_LE, sec, nsec, self._head,
                                 n, *position, n, *velocity, n, *effort)


def hip_state_values(hip, ankle_torque: float) -> tuple:
    """(position, velocity, effort) of ``hip_state`` from a simulator HipState.

    A hip state with ``torso_pitch`` or ``stance_roll`` adds the entries of
    that body's ``hip_joints``, in their order.
    """
    pos = [hip.stance_pitch, hip.hip_pitch, hip.hip_x, hip.hip_z]
    vel = [hip.stance_pitch_rate, hip.hip_pitch_rate, hip.hip_vx, hip.hip_vz]
    eff = [ankle_torque, hip.hip_pitch_effort, 0.0, 0.0]
    if hasattr(hip, "torso_pitch"):
        pos.append(hip.torso_pitch)
        vel.append(hip.torso_pitch_rate)
        eff.append(hip.hip_torque)
    if hasattr(hip, "stance_roll"):
        pos += [hip.stance_roll, hip.hip_roll, hip.hip_y]
        vel += [hip.stance_roll_rate, 0.0, hip.hip_vy]
        eff += [0.0, 0.0, 0.0]
    return tuple(pos), tuple(vel), tuple(eff)


def top_values(step: int, pitch_rate: float, extra=None, names=TOP_JOINTS) -> tuple:
    """(names, position, velocity) of a ``top`` message.

    ``extra``: (angle rad, rate rad/s) at this TOP of the body's third entry
    ``names[2]`` (the torso angle for the walker with a torso, the roll for
    the walker with roll, the swing leg for the walker with leg mass); None
    for the planar walker.
    """
    pos, vel = [0.0, float(step)], [float(pitch_rate), 0.0]
    if extra is not None:
        pos.append(float(extra[0]))
        vel.append(float(extra[1]))
    return tuple(names), pos, vel


class MessageError(ValueError):
    """A message that cannot be used; the text says why."""


@dataclass(frozen=True)
class TopEvent:
    """One TOP, as the controller reads it from ``top``."""

    stamp_ns: int
    step: int
    pitch_rate: float          # rad/s
    torso_angle: float | None = None   # rad at TOP (walker with a torso), else None
    torso_rate: float | None = None    # rad/s at TOP (walker with a torso), else None
    roll: float | None = None          # rad at TOP (walker with roll), else None
    roll_rate: float | None = None     # rad/s at TOP (walker with roll), else None
    swing_angle: float | None = None   # rad, swing leg's hip angle at TOP (walker with leg mass), else None
    swing_rate: float | None = None    # rad/s at TOP (walker with leg mass), else None

    def state(self, state_names) -> list:
        """The Poincare state a policy with ``state_names`` looks up; MessageError if absent."""
        out = []
        for n in state_names:
            v = getattr(self, n, None)
            if v is None:
                raise MessageError(f"the policies need the TOP's {n}, which this top message "
                                   f"does not carry (is the simulator running another model?)")
            out.append(v)
        return out


@dataclass(frozen=True)
class StepCommand:
    """One ``step_command``: the actions answering the TOP at ``stamp_ns``."""

    stamp_ns: int
    step_angle: float          # rad, hip_pitch position
    ankle_torque: float        # N m, stance_pitch effort
    step_index: int | None = None      # TOP answered, if given
    lateral_step_angle: float = 0.0    # rad, hip_roll position (0 for planar)
    torso_pitch: float = 0.0           # rad, torso_pitch position (0 for planar)
    stand: bool = False                # 'stand' position 1: after this step, the standing law

    def extras(self, entries) -> tuple:
        """The values of the ``step_command`` entries ``entries`` (a body's ``command_extras``)."""
        by_entry = {"hip_roll": self.lateral_step_angle, "torso_pitch": self.torso_pitch}
        return tuple(by_entry[n] for n in entries)


def _table(names, values, what: str) -> dict:
    names = list(names)
    values = list(values)
    if len(set(names)) != len(names):
        raise MessageError(f"duplicate joint names {names}")
    if values and len(values) != len(names):
        raise MessageError(f"{what} has {len(values)} entries for {len(names)} names")
    return dict(zip(names, values)) if values else {}


def _finite(value, what: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise MessageError(f"{what} is not finite ({v!r})")
    return v


def _index(value, what: str) -> int:
    v = _finite(value, what)
    if v < 0 or v != int(v):
        raise MessageError(f"{what} must be a non-negative whole number, got {v!r}")
    return int(v)


#: ``top`` entries beyond the pitch rate -> the TopEvent fields of their (position, velocity)
_TOP_EXTRAS = {"torso_pitch": ("torso_angle", "torso_rate"), "stance_roll": ("roll", "roll_rate"),
               "hip_pitch": ("swing_angle", "swing_rate")}


def parse_top(stamp_ns: int, names, position, velocity) -> TopEvent:
    """A TopEvent from a ``top`` message's fields; raises MessageError."""
    pos = _table(names, position, "position")
    vel = _table(names, velocity, "velocity")
    if "stance_pitch" not in vel:
        raise MessageError("no stance_pitch velocity (the TOP pitch rate)")
    if "step_index" not in pos:
        raise MessageError("no step_index position")
    extra = {}
    for entry, fields in _TOP_EXTRAS.items():
        if entry in pos:
            for name, value in zip(fields, (pos[entry], vel.get(entry, 0.0))):
                extra[name] = _finite(value, "TOP " + name.replace("_", " "))
    return TopEvent(int(stamp_ns), _index(pos["step_index"], "step_index"),
                    _finite(vel["stance_pitch"], "TOP pitch rate"), **extra)


def parse_step_command(stamp_ns: int, names, position, effort, model: str = "planar") -> StepCommand:
    """A StepCommand from a ``step_command`` message's fields; raises MessageError.

    Only the form is checked here (entries present and finite); the ranges
    are the simulator's to check.  Entries the ``model`` does not take
    (beyond its registry ``command_extras``: ``hip_roll`` and ``torso_pitch``
    for the planar walker, ``hip_roll`` for the walker with a torso) must be absent or 0.
    """
    pos = _table(names, position, "position")
    eff = _table(names, effort, "effort")
    if "hip_pitch" not in pos:
        raise MessageError("no hip_pitch position (the step angle)")
    if "stance_pitch" not in eff:
        raise MessageError("no stance_pitch effort (the ankle torque)")
    step_index = _index(pos["step_index"], "step_index") if "step_index" in pos else None
    roll = _finite(pos.get("hip_roll", 0.0), "hip_roll")
    torso = _finite(pos.get("torso_pitch", 0.0), "torso_pitch")
    extras = walkers.ros_fields(model).command_extras
    for name, value in (("hip_roll", roll), ("torso_pitch", torso)):
        if name not in extras and abs(value) > 1e-9:
            raise MessageError(f"the {model} model takes no {name} (got {value})")
    stand = _finite(pos.get("stand", 0.0), "stand") > 0.5
    return StepCommand(int(stamp_ns), _finite(pos["hip_pitch"], "step angle"),
                       _finite(eff["stance_pitch"], "ankle torque"), step_index, roll, torso, stand)


def is_start_command(names, position) -> bool:
    """A ``step_command`` whose only entry is ``start`` with position 1: leave standing."""
    return list(names) == ["start"] and len(position) == 1 and position[0] == 1.0


def start_command_values() -> tuple:
    """(names, position, effort) of the command that releases the standing walker."""
    return ["start"], [1.0], [0.0]


def stand_law_values(axes, tables, labels=("stance_pitch", "stance_pitch_rate"), transform=None) -> tuple:
    """``stand_law`` (std_msgs/Float64MultiArray) content: (dims, data_offset, data).

    dims: one per grid axis (``labels``, sizes n_1..n_d), then, with more than
    one action, ``action`` (size k), over a row-major table (action fastest):
    the planar walker's ``stance_pitch`` x ``stance_pitch_rate`` ankle torques
    (N m), the torso's 4-D grid of (ankle torque, torso target).  data[0:2d]
    = first and last value of each uniform axis; with a ``transform`` (the
    grid is over z = T x, T d x d), the d*d entries of T follow row by row;
    the table starts at data_offset = 2d (+ d*d).  The planar law's layout is
    ``stance_pitch``, ``stance_pitch_rate`` with data_offset 4.
    """
    axes = [list(map(float, a)) for a in axes]
    tables = [[float(x) for x in t] for t in tables]
    sizes = [len(a) for a in axes] + ([len(tables)] if len(tables) > 1 else [])
    names = list(labels) + (["action"] if len(tables) > 1 else [])
    dims = [(n, sz, int(math.prod(sizes[i:]))) for i, (n, sz) in enumerate(zip(names, sizes))]
    data = [x for a in axes for x in (a[0], a[-1])]
    if transform is not None:
        data += [float(x) for row in transform for x in row]
    data += [x for row in zip(*tables) for x in row]
    return dims, len(data) - len(tables[0]) * len(tables), data


def parse_stand_law(dims, data_offset: int, data, limits=(1.0,), labels=("stance_pitch", "stance_pitch_rate")):
    """(axes, tables, transform or None) from a ``stand_law`` message; raises MessageError.

    ``labels``: the grid axes the body's law has (the planar walker's
    ``stance_pitch``, ``stance_pitch_rate``; the torso's four); ``limits``:
    each action's bound (one per action table).
    """
    import numpy as np
    names = [d[0] for d in dims]
    k = len(limits)
    want = list(labels) + (["action"] if k > 1 else [])
    d = len(labels)
    if names != want:
        raise MessageError(f"stand_law layout must be dims {', '.join(want)} (got {', '.join(names) or 'none'})")
    sizes = [int(x[1]) for x in dims]
    if k > 1 and sizes[-1] != k:
        raise MessageError(f"stand_law must carry {k} actions, got {sizes[-1]}")
    n = sizes[:d]
    if min(n) < 2:
        raise MessageError("stand_law needs at least 2 points on every axis")
    if data_offset not in (2 * d, 2 * d + d * d):
        raise MessageError(f"stand_law data_offset must be {2 * d} or {2 * d + d * d} (with a transform), "
                           f"got {data_offset}")
    total = int(np.prod(n)) * k
    if len(data) != data_offset + total:
        raise MessageError(f"stand_law has {len(data)} values, expected {data_offset} + {' x '.join(map(str, n))}"
                           + (f" x {k}" if k > 1 else ""))
    a = np.asarray(data, dtype=float)
    table = a[data_offset:].reshape(-1, k)
    if not np.all(np.isfinite(a)) or np.any(np.abs(table) > np.asarray(limits, float) + 1e-9):
        raise MessageError("stand_law values must be finite, actions within their limits")
    bounds = a[:2 * d].reshape(d, 2)
    if not np.all(bounds[:, 1] > bounds[:, 0]):
        raise MessageError("stand_law axis bounds must increase")
    transform = a[2 * d:data_offset].reshape(d, d) if data_offset > 2 * d else None
    axes = [np.linspace(lo, hi, m) for (lo, hi), m in zip(bounds, n)]
    return axes, [table[:, j].reshape(n) for j in range(k)], transform


def step_command_values(step_angle: float, ankle_torque: float, step: int,
                        torso_target: float = 0.0, step_roll: float = 0.0) -> tuple:
    """(names, position, effort) of a ``step_command`` (torso target and roll 0 if unused)."""
    return (STEP_COMMAND_JOINTS,
            [float(step_angle), 0.0, float(step_roll), float(torso_target), float(step)],
            [0.0, float(ankle_torque), 0.0, 0.0, 0.0])


def stick_figure(hip, leg_length: float, ground_half_length: float = 5.0,
                 torso_length: float = 0.0) -> dict:
    """Points (x, z) of the walker's stick figure for display.

    ``stance`` and ``swing`` legs as [foot, hip] pairs (the swing leg is the
    mirror swing of the model: its foot at the mirror image of the stance
    foot), the ``hip``, and a ``ground`` line with ``ticks`` every metre so
    that forward motion shows against a fixed world.  A hip state with a
    torso adds ``torso``, [hip, torso mass] (``torso_length`` m above the hip).
    """
    hx, hz = hip.hip_x, hip.hip_z
    fz = getattr(hip, "foot_z", 0.0)     # stance foot height (terrain; 0 on flat ground)
    swing_foot = (hip.foot_x + 2.0 * leg_length * math.sin(hip.stance_pitch), fz)
    lo = math.floor(hx - ground_half_length)
    hi = math.ceil(hx + ground_half_length)
    fig = {
        "stance": [(hip.foot_x, fz), (hx, hz)],
        "swing": [swing_foot, (hx, hz)],
        "hip": (hx, hz),
        "ground": [(float(lo), 0.0), (float(hi), 0.0)],
        "ticks": [p for x in range(lo, hi + 1) for p in ((float(x), 0.0), (float(x), -0.05))],
    }
    if hasattr(hip, "torso_pitch"):
        fig["torso"] = [(hx, hz), (hx + torso_length * math.sin(hip.torso_pitch),
                                   hz + torso_length * math.cos(hip.torso_pitch))]
    return fig


def status_values(state: str, step: int, sim_time_ns: int, fallen: bool, fall_reason: str,
                  model: str, top_pitch_rate: float, counts: dict, extra: dict | None = None) -> list:
    """(key, value) string pairs of the sim's DiagnosticStatus.

    ``counts`` maps each resolved topic name to the number of messages the
    node published on it; each becomes a key ``count:<topic>``.
    """
    pairs = [
        ("state", state),
        ("step", str(int(step))),
        ("sim_time", f"{sim_time_ns / 1e9:.6f}"),
        ("sim_time_ns", str(int(sim_time_ns))),
        ("fallen", "true" if fallen else "false"),
        ("fall_reason", fall_reason),
        ("model", model),
        ("top_pitch_rate", f"{top_pitch_rate:.6f}"),
    ]
    pairs += [(k, str(v)) for k, v in (extra or {}).items()]
    return pairs + [(f"count:{topic}", str(int(counts[topic]))) for topic in sorted(counts)]


def parse_counts(pairs) -> dict:
    """Topic -> message count from a status message's (key, value) pairs."""
    return {k[len("count:"):]: int(v) for k, v in pairs if k.startswith("count:")}
