"""Recovery of a bag whose recorder was killed or whose file was damaged.

:func:`recover_bag` reads every readable message with the tolerant reader,
writes them with :class:`BagWriter` into a new, complete ``.mcap`` (summary,
chunk and message indexes, the ``rosbag2`` metadata record) next to the old
one, and only then moves the old file aside as ``<name>.mcap.damaged`` (and
an old ``metadata.yaml`` as ``metadata.yaml.damaged``) and writes a fresh
``metadata.yaml``.  The original bytes are never overwritten or deleted.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BagUnreadableError, MessageDefinitionNotFoundError
from .metadata import METADATA_FILE, write_metadata_yaml
from .msgdefs import message_definition
from .reader import BagReader, ReadReport, resolve_bag
from .writer import DEFAULT_CHUNK_SIZE, BagWriter


@dataclass
class RecoveryReport:
    """What :func:`recover_bag` did."""

    bag_dir: str
    mcap_path: str
    repaired: bool                       # a new .mcap and/or metadata.yaml was written
    damaged_path: str | None = None      # where the original .mcap now is
    metadata_damaged_path: str | None = None
    messages: int = 0                    # messages in the recovered bag
    per_topic: dict = field(default_factory=dict)
    read: ReadReport | None = None       # what the tolerant reader found

    def describe(self) -> str:
        if not self.repaired:
            lines = [f"{self.bag_dir}: bag is complete, nothing to recover"]
        else:
            lines = [f"{self.bag_dir}: recovered {self.messages} messages into {self.mcap_path}"]
            if self.damaged_path:
                lines.append(f"original file kept as {self.damaged_path}")
            if self.metadata_damaged_path:
                lines.append(f"old metadata kept as {self.metadata_damaged_path}")
        lines += [f"  {t}: {n}" for t, n in sorted(self.per_topic.items())]
        if self.read is not None and not self.read.ok:
            lines.append(self.read.describe())
        return "\n".join(lines)


def _free_name(path: Path) -> Path:
    k = 0
    while (out := path.with_name(f"{path.name}.{k}" if k else path.name)).exists():
        k += 1
    return out


def _add_topic(writer: BagWriter, reader: BagReader, cid: int) -> int:
    """Add channel ``cid`` of the damaged file to ``writer`` with its recorded schema and QoS."""
    ch = reader.channels[cid]
    definition = reader.definition_of(ch)
    if definition is None and reader.type_from_metadata(ch.topic):   # schema lost: look it up
        definition = message_definition(reader.type_from_metadata(ch.topic))
    if definition is None:
        raise MessageDefinitionNotFoundError(f"the schema of {ch.topic} is lost")
    return writer.add_topic(ch.topic, definition.type_name, reader.qos_of(ch), definition=definition)


def recover_bag(bag, *, force: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoveryReport:
    """Rebuild the summary and ``metadata.yaml`` of ``bag`` (directory or ``.mcap``).

    Returns a :class:`RecoveryReport`.  A bag that is already complete and has
    its ``metadata.yaml`` is left alone unless ``force``.  Raises
    :class:`BagUnreadableError` (leaving every file untouched) when not a
    single topic or message can be read.
    """
    bag_dir, mcap = resolve_bag(bag)
    reader = BagReader(mcap)
    tmp = mcap.with_name(mcap.name + ".recovering")
    tmp.unlink(missing_ok=True)   # our own leftover from an interrupted recovery
    custom = dict((reader.metadata or {}).get("custom_data") or {})
    writer = BagWriter(bag_dir, chunk_size, file_name=mcap.name, write_path=tmp, metadata_file=False,
                       custom_data=custom)
    ids: dict = {}
    skipped = 0
    try:
        for cid, seq, log, pub, data, _name, _type in reader.raw_messages():
            if cid not in ids:
                try:
                    ids[cid] = _add_topic(writer, reader, cid)
                except MessageDefinitionNotFoundError:
                    ids[cid] = None
            if ids[cid] is None:
                skipped += 1
            else:
                writer.write(ids[cid], data, log, pub, seq)
        for cid in sorted(set(reader.channels) - set(ids)):   # topics that kept no message
            try:
                _add_topic(writer, reader, cid)
            except (MessageDefinitionNotFoundError, ValueError):
                pass
        report = reader.report
        report.messages -= skipped
        if not writer.counts and not reader.channels:
            raise BagUnreadableError(f"nothing could be read from {mcap} "
                                     "(every file left as it was):\n"
                                     + report.describe())
        writer.custom_data["dp_walker.recovered_from"] = f"{mcap.name}.damaged"
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    out = RecoveryReport(str(bag_dir), str(mcap), repaired=True, messages=writer.message_count,
                         per_topic=writer.counts, read=report)
    if report.ok and not force:
        tmp.unlink()
        if reader.metadata is not None:
            out.repaired = False
            return out
        writer.info["custom_data"] = custom or None   # the file itself was fine
    else:
        damaged = _free_name(mcap.with_name(mcap.name + ".damaged"))
        os.rename(mcap, damaged)
        os.rename(tmp, mcap)
        out.damaged_path = str(damaged)
    old_meta = bag_dir / METADATA_FILE
    if old_meta.exists():
        moved = _free_name(old_meta.with_name(METADATA_FILE + ".damaged"))
        os.rename(old_meta, moved)
        out.metadata_damaged_path = str(moved)
    write_metadata_yaml(bag_dir, writer.info)
    return out
