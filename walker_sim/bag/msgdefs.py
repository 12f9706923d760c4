"""Message definitions as rosbag2 stores them: ``ros2msg`` schema text and RIHS01 hash.

rosbag2 writes the installed ``.msg`` verbatim, then for each dependency
(depth first, sorted, once each) a line of 80 ``=``, ``MSG: pkg/Type`` and its
file; ``rosbags`` (``get_types_from_msg``) finds the dependencies.  rosbags'
``generate_msgdef`` is not used: it drops comments and defaults and orders
by field.  The hash is rosidl's (``<Type>.json`` beside the ``.msg``); only a
type without one is hashed by ``Typestore.hash_rihs01``, which gets ``char``
wrong (``std_msgs/msg/Char``).  ``test_bag`` shows both cases.  Files are found
with ``ament_index_python`` (``AMENT_PREFIX_PATH``), then ``<sys.prefix>/share``.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from .errors import MessageDefinitionNotFoundError

DELIMITER = "=" * 80 + "\n"
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_NAME})/(?:({_NAME})/)?({_NAME})$")


@dataclass(frozen=True)
class MessageDefinition:
    """What a bag needs to know about one message type."""

    type_name: str   # 'pkg/msg/Type'
    encoding: str    # 'ros2msg'
    text: str        # the full schema text, dependencies included
    type_hash: str   # 'RIHS01_<64 hex>'


def normalize_type_name(type_name: str) -> str:
    """'pkg/msg/Type' for 'pkg/Type' or 'pkg/msg/Type'; ValueError otherwise."""
    m = _TYPE_NAME.match(type_name.strip())
    if not m:
        raise ValueError(f"message type {type_name!r} is not of the form 'pkg/msg/Type'")
    return f"{m.group(1)}/{m.group(2) or 'msg'}/{m.group(3)}"


def interface_file(type_name: str) -> Path:
    """``share/<pkg>/msg/<Type>.msg``: the ament index first, then sys.prefix."""
    pkg, ns, name = normalize_type_name(type_name).split("/")
    shares = []
    try:
        from ament_index_python.packages import get_package_share_directory
        shares.append(Path(get_package_share_directory(pkg)))
    except Exception:  # PackageNotFoundError, or AMENT_PREFIX_PATH unset
        pass
    shares += [Path(p) / "share" / pkg for p in (sys.prefix, os.environ.get("VIRTUAL_ENV")) if p]
    for share in shares:
        if (share / ns / f"{name}.msg").is_file():
            return share / ns / f"{name}.msg"
    raise MessageDefinitionNotFoundError(
        f"no .msg file for {type_name!r} (looked in: {', '.join(str(s / ns) for s in shares)}); "
        f"install the package that defines it and set AMENT_PREFIX_PATH to its install prefix")


def _nested(field) -> str | None:
    """The type a parsed field refers to ('pkg/msg/Type'), or None for a primitive."""
    node, arg = field
    if node in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        node, arg = arg[0]
    return arg if node == Nodetype.NAME else None


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """Schema text and type hash of ``type_name`` exactly as rosbag2 would record them."""
    root = normalize_type_name(type_name)
    store = get_typestore(Stores.EMPTY)
    seen = set()

    def text_of(name: str) -> str:
        text = interface_file(name).read_text(encoding="utf-8")
        types = get_types_from_msg(text, name)
        store.register(types)
        out = text
        deps = {_nested(f) for _field, f in types[name][1]} - {None}
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                short = dep.replace("/msg/", "/")
                out += "\n" + DELIMITER + "MSG: " + short + "\n" + text_of(dep)
        return out

    text = text_of(root)
    installed = interface_file(root).with_suffix(".json")
    if installed.is_file():
        hashes = json.loads(installed.read_text(encoding="utf-8")).get("type_hashes", [])
        if hashes:
            return MessageDefinition(root, "ros2msg", text, hashes[0]["hash_string"])
    return MessageDefinition(root, "ros2msg", text, store.hash_rihs01(root))
