"""Error classes of :mod:`walker_sim.bag`; each message says what to do."""
from __future__ import annotations


class BagError(Exception):
    """Base class of every error raised by :mod:`walker_sim.bag`."""


class BagNotFoundError(BagError, FileNotFoundError):
    """The bag directory or its ``.mcap`` file does not exist."""


class BagExistsError(BagError, FileExistsError):
    """A writer would overwrite an existing bag."""


class BagUnreadableError(BagError):
    """Not a single message could be read from the bag."""


class MessageDefinitionNotFoundError(BagError, LookupError):
    """No ``share/<pkg>/msg/<Type>.msg`` was found for a type."""


class UnknownTopicError(BagError, KeyError):
    """A message was written to a topic that was never added with ``add_topic``."""

    def __str__(self) -> str:  # KeyError would print the repr of the args
        return str(self.args[0]) if self.args else ""
