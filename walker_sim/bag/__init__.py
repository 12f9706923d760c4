"""rosbag2-compatible MCAP bags on the ``mcap`` library: writing, tolerant reading, recovery.

* :class:`BagWriter` writes ``<bag_dir>/<name>_0.mcap`` through
  ``mcap.writer.Writer`` (profile ``ros2``, ``ros2msg`` schemas, ``cdr``
  messages, zstd chunks flushed as they fill, summary with chunk and message
  indexes, a ``rosbag2`` metadata record) and ``metadata.yaml`` version 9.
* :class:`BagReader` / :func:`read_bag` read what is readable from a
  truncated or corrupt bag (``mcap.stream_reader``) and report what was lost
  (:class:`ReadReport`).
* :func:`recover_bag` rebuilds a complete bag after the recorder was killed.
* :func:`message_definition` gives the schema text and RIHS01 hash that
  rosbag2 records for a type (parsed by ``rosbags``).

No rclpy here.
"""
from .errors import (BagError, BagExistsError, BagNotFoundError, BagUnreadableError,
                     MessageDefinitionNotFoundError, UnknownTopicError)
from .metadata import qos_profile, read_metadata_yaml
from .msgdefs import MessageDefinition, message_definition, normalize_type_name
from .reader import BagMessage, BagReader, Damage, ReadReport, TopicInfo, read_bag, resolve_bag
from .recover import RecoveryReport, recover_bag
from .writer import DEFAULT_CHUNK_SIZE, BagWriter

__all__ = [
    "BagError", "BagExistsError", "BagNotFoundError", "BagUnreadableError",
    "MessageDefinitionNotFoundError", "UnknownTopicError",
    "qos_profile", "read_metadata_yaml",
    "MessageDefinition", "message_definition", "normalize_type_name",
    "BagMessage", "BagReader", "Damage", "ReadReport", "TopicInfo", "read_bag", "resolve_bag",
    "RecoveryReport", "recover_bag",
    "DEFAULT_CHUNK_SIZE", "BagWriter",
]
