"""rosbag2 ``metadata.yaml`` (version 9) and QoS profiles as version 9 writes them (no rclpy).

A QoS profile is a dict: ``history``, ``depth``, ``reliability``, ``durability``,
``liveliness``, ``avoid_ros_namespace_conventions`` and ``deadline``, ``lifespan``,
``liveliness_lease_duration`` as ``{sec, nsec}`` (infinite: ``RMW_DURATION_INFINITE``).
"""
from __future__ import annotations

import os
from pathlib import Path

import yaml

METADATA_VERSION = 9
METADATA_FILE = "metadata.yaml"
ROS_DISTRO = "jazzy"
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profile(*, reliability: str = "reliable", durability: str = "volatile",
                history: str = "keep_last", depth: int = 10) -> dict:
    """A version-9 QoS dict with infinite deadline/lifespan/lease and automatic liveliness."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def dump_qos_profiles(profiles: list) -> str:
    """The string rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    if not profiles:
        return ""
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False)


def load_qos_profiles(text) -> list:
    """Inverse of :func:`dump_qos_profiles`."""
    out = yaml.safe_load(text) if text else []
    return out if isinstance(out, list) else []


def bag_metadata(*, relative_path: str, topics: list, start_ns: int, end_ns: int,
                 custom_data: dict | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping of a one-file MCAP bag.

    ``topics``: (name, :class:`~.msgdefs.MessageDefinition`, offered QoS dicts, message count).
    """
    count = sum(t[3] for t in topics)
    start = start_ns if count else 0
    duration = max(0, end_ns - start_ns) if count else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": name, "type": d.type_name, "serialization_format": "cdr",
                                "offered_qos_profiles": list(qos),
                                "type_description_hash": d.type_hash},
             "message_count": n}
            for name, d, qos, n in topics],
        # chunk compression is internal to the MCAP file: rosbag2 then writes ''
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [relative_path],
        "files": [{"path": relative_path, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ROS_DISTRO,
    }


def serialize_metadata(info: dict) -> str:
    """YAML of the inner mapping, as stored in the MCAP ``rosbag2`` metadata record."""
    return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)


def write_metadata_yaml(bag_dir, info: dict) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (temporary file, then rename)."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump({"rosbag2_bagfile_information": info}, f, default_flow_style=False,
                       sort_keys=False)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_metadata_yaml(bag_dir) -> dict | None:
    """The inner mapping of ``bag_dir/metadata.yaml``; None if missing or unreadable."""
    path = Path(bag_dir) / METADATA_FILE
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        info = data["rosbag2_bagfile_information"]
        return info if isinstance(info, dict) else None
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return None
