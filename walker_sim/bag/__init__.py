"""rosbag2-compatible MCAP bags on the ``mcap`` library (no rclpy).

:class:`BagWriter` writes them, :class:`BagReader` / :func:`read_bag` read
what is readable of a damaged one and say what was lost (:class:`ReadReport`),
:func:`recover_bag` rebuilds one whose recorder was killed, and
:func:`message_definition` gives a type's schema text and RIHS01 hash.
See docs/recording.md.
"""
from .errors import (BagError, BagExistsError, BagNotFoundError, BagUnreadableError,
                     MessageDefinitionNotFoundError, UnknownTopicError)
from .metadata import qos_profile, read_metadata_yaml
from .msgdefs import MessageDefinition, message_definition, normalize_type_name
from .reader import BagMessage, BagReader, Damage, ReadReport, TopicInfo, read_bag, resolve_bag
from .recover import RecoveryReport, recover_bag
from .writer import DEFAULT_CHUNK_SIZE, BagWriter

__all__ = ["BagError", "BagExistsError", "BagNotFoundError", "BagUnreadableError",
           "MessageDefinitionNotFoundError", "UnknownTopicError", "qos_profile",
           "read_metadata_yaml", "MessageDefinition", "message_definition", "normalize_type_name",
           "BagMessage", "BagReader", "Damage", "ReadReport", "TopicInfo", "read_bag",
           "resolve_bag", "RecoveryReport", "recover_bag", "DEFAULT_CHUNK_SIZE", "BagWriter"]
