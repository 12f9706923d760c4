"""Real CDR bytes of the walker's message types, made with the rosbags serializer.

(``rclpy.serialization.serialize_message`` would append 8 stray bytes to a
JointState, which readers reject; rosbags writes exactly what the wire holds.)
"""
from __future__ import annotations

import numpy as np
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types

JOINT_STATE = "sensor_msgs/msg/JointState"
CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
DIAGNOSTIC_STATUS = "diagnostic_msgs/msg/DiagnosticStatus"


def serialize(msg, type_name: str) -> bytes:
    return bytes(TS.serialize_cdr(msg, type_name))


def deserialize(data: bytes, type_name: str):
    return TS.deserialize_cdr(data, type_name)


def stamp(t_ns: int):
    return T["builtin_interfaces/msg/Time"](sec=int(t_ns // 1_000_000_000),
                                            nanosec=int(t_ns % 1_000_000_000))


def header(t_ns: int, frame_id: str = ""):
    return T["std_msgs/msg/Header"](stamp=stamp(t_ns), frame_id=frame_id)


def joint_state(t_ns: int, names, position=(), velocity=(), effort=(), frame_id: str = ""):
    return T[JOINT_STATE](header=header(t_ns, frame_id), name=list(names),
                          position=np.asarray(position, dtype=np.float64),
                          velocity=np.asarray(velocity, dtype=np.float64),
                          effort=np.asarray(effort, dtype=np.float64))


def joint_state_cdr(i: int) -> bytes:
    """The hip_state of sim tick ``i`` (1 ms): two joints, each value a function of i."""
    return serialize(joint_state(i * 1_000_000, ["stance", "hip"], [1e-3 * i, -2e-3 * i],
                                 [0.5 + 1e-4 * i, 1.0], [0.0, 0.25]), JOINT_STATE)


def clock_cdr(i: int) -> bytes:
    return serialize(T[CLOCK](clock=stamp(i * 1_000_000)), CLOCK)


def string_cdr(text: str) -> bytes:
    return serialize(T[STRING](data=text), STRING)


def status_cdr(values: dict, message: str = "walking", level: int = 0) -> bytes:
    kv = T["diagnostic_msgs/msg/KeyValue"]
    return serialize(T[DIAGNOSTIC_STATUS](level=level, name="walker_sim",
                                          message=message, hardware_id="planar",
                                          values=[kv(key=k, value=str(v)) for k, v in values.items()]),
                     DIAGNOSTIC_STATUS)


def marker_array_cdr(t_ns: int, n: int = 3) -> bytes:
    m = T["visualization_msgs/msg/Marker"]
    g = T["geometry_msgs/msg/Point"]
    markers = []
    for k in range(n):
        markers.append(m(
            header=header(t_ns, "world"), ns="walker", id=k, type=4, action=0,
            pose=T["geometry_msgs/msg/Pose"](position=g(x=0.0, y=0.0, z=0.0),
                                             orientation=T["geometry_msgs/msg/Quaternion"](
                                                 x=0.0, y=0.0, z=0.0, w=1.0)),
            scale=T["geometry_msgs/msg/Vector3"](x=0.02, y=0.02, z=0.02),
            color=T["std_msgs/msg/ColorRGBA"](r=1.0, g=0.0, b=0.0, a=1.0),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
            points=[g(x=0.1 * k, y=0.0, z=1.0), g(x=0.1 * k + 0.05, y=0.0, z=0.0)], colors=[],
            texture_resource="", texture=T["sensor_msgs/msg/CompressedImage"](
                header=header(t_ns), format="", data=np.zeros(0, dtype=np.uint8)),
            uv_coordinates=[], text=f"leg {k}", mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="",
                                                           data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False))
    return serialize(T[MARKER_ARRAY](markers=markers), MARKER_ARRAY)
