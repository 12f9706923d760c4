"""Message definitions as rosbag2 stores them: ``ros2msg`` schema text and RIHS01 hash.

rosbag2 (``LocalMessageDefinitionSource``) writes, for a type such as
``sensor_msgs/msg/JointState``:

* the text of ``share/sensor_msgs/msg/JointState.msg``;
* then, for each dependency depth first, in sorted order and each only once, a
  line of 80 ``=``, a line ``MSG: pkg/Type`` and that type's text.

Dependencies are the field types at the start of a line that are not
primitives; a type without a package (``Header header`` inside std_msgs) is
in the package of the file that names it.  The RIHS01 type hash is read from
the ``<Type>.json`` that rosidl installs next to the ``.msg``.

Files are found with ``ament_index_python`` (so ``AMENT_PREFIX_PATH`` must be
set), falling back to ``<sys.prefix>/share``.  No rclpy is needed.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .errors import MessageDefinitionNotFoundError

DELIMITER = "=" * 80 + "\n"

# The same patterns rosbag2 uses (local_message_definition_source.cpp).
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string"})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


@dataclass(frozen=True)
class MessageDefinition:
    """What a bag needs to know about one message type."""

    type_name: str   # 'pkg/msg/Type'
    encoding: str    # 'ros2msg' (or 'ros2idl' when only an .idl exists)
    text: str        # the full schema text, dependencies included
    type_hash: str   # 'RIHS01_<64 hex>' ('' when the .json is missing)


def split_type_name(type_name: str) -> tuple:
    """('pkg', 'msg', 'Type') from 'pkg/msg/Type' or 'pkg/Type'; ValueError otherwise."""
    m = _TYPE_NAME.match(type_name.strip())
    if not m:
        raise ValueError(f"message type {type_name!r} is not of the form 'pkg/msg/Type'")
    return m.group(1), m.group(2) or "msg", m.group(3)


def normalize_type_name(type_name: str) -> str:
    """'pkg/msg/Type' for 'pkg/Type' or 'pkg/msg/Type'."""
    return "/".join(split_type_name(type_name))


def share_directories(package: str) -> list:
    """Candidate ``share/<package>`` directories: the ament index first, then sys.prefix."""
    out = []
    try:
        from ament_index_python.packages import get_package_share_directory
        out.append(Path(get_package_share_directory(package)))
    except Exception:  # PackageNotFoundError, or AMENT_PREFIX_PATH unset
        pass
    for prefix in (sys.prefix, os.environ.get("VIRTUAL_ENV")):
        if prefix:
            p = Path(prefix) / "share" / package
            if p not in out:
                out.append(p)
    return out


def interface_file(type_name: str, extension: str) -> Path:
    """Path of ``share/<pkg>/<ns>/<Type><extension>``; MessageDefinitionNotFoundError if absent."""
    pkg, ns, name = split_type_name(type_name)
    tried = []
    for share in share_directories(pkg):
        p = share / ns / f"{name}{extension}"
        if p.is_file():
            return p
        tried.append(str(p))
    raise MessageDefinitionNotFoundError(
        f"no {extension} file for {type_name!r} (looked in: {', '.join(tried) or 'nowhere'}); "
        f"install the package that defines it and set AMENT_PREFIX_PATH to its install prefix")


def _dependencies(text: str, package: str, encoding: str) -> list:
    if encoding == "ros2idl":
        return sorted(set(_IDL_INCLUDE.findall(text)))
    deps = set()
    for field_type in _MSG_FIELD_TYPE.findall(text):
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


def _full_text(root: str, encoding: str) -> str:
    extension = ".msg" if encoding == "ros2msg" else ".idl"
    header = "MSG: " if encoding == "ros2msg" else "IDL: "
    seen = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionNotFoundError(f"dependencies of {root!r} nest too deeply")
        text = interface_file(type_name, extension).read_text(encoding="utf-8")
        out = text
        for dep in _dependencies(text, split_type_name(type_name)[0], encoding):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + header + dep + "\n" + append(dep, depth - 1)
        return out

    body = append(root, 50)
    return body if encoding == "ros2msg" else DELIMITER + header + root + "\n" + body


def type_hash(type_name: str) -> str:
    """RIHS01 hash of a type from its ``.json`` ('' if rosidl installed no .json)."""
    try:
        path = interface_file(type_name, ".json")
    except MessageDefinitionNotFoundError:
        return ""
    hashes = json.loads(path.read_text(encoding="utf-8")).get("type_hashes", [])
    return hashes[0]["hash_string"] if hashes else ""


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """Schema text and type hash of ``type_name`` exactly as rosbag2 would record them."""
    name = normalize_type_name(type_name)
    try:
        interface_file(name, ".msg")
        encoding = "ros2msg"
    except MessageDefinitionNotFoundError:
        interface_file(name, ".idl")  # raises with the full explanation if neither exists
        encoding = "ros2idl"
    return MessageDefinition(name, encoding, _full_text(name, encoding), type_hash(name))
