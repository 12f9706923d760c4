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


def _move_aside(path: Path) -> Path:
    """Rename ``path`` to ``<path>.damaged`` (``.damaged.1``, ... if taken); returns the new path."""
    k = 0
    while (out := path.with_name(f"{path.name}.damaged" + (f".{k}" if k else ""))).exists():
        k += 1
    os.rename(path, out)
    return out


def recover_bag(bag, *, force: bool = False, chunk_size: int = DEFAULT_CHUNK_SIZE) -> RecoveryReport:
    """Rebuild the summary and ``metadata.yaml`` of ``bag`` (directory or ``.mcap``).

    Returns a :class:`RecoveryReport`.  A bag that is already complete and has
    its ``metadata.yaml`` is left alone unless ``force``.  Raises
    :class:`BagUnreadableError` (leaving every file untouched) when not a
    single topic or message can be read.  A topic whose schema record is lost
    takes its type from ``metadata.yaml`` and its definition from the
    installed files; without either, its messages are dropped.
    """
    bag_dir, mcap = resolve_bag(bag)
    reader = BagReader(mcap)
    tmp = mcap.with_name(mcap.name + ".recovering")
    tmp.unlink(missing_ok=True)   # our own leftover from an interrupted recovery
    custom = dict((reader.metadata or {}).get("custom_data") or {})
    writer = BagWriter(bag_dir, chunk_size, file_name=mcap.name, write_path=tmp, metadata_file=False,
                       custom_data=custom)
    ids: dict = {}    # channel id in the damaged file -> in the new one (None: cannot be written)

    def add_topic(cid: int) -> int | None:
        info = reader.topic_info(cid)
        try:
            return writer.add_topic(info.name, info.type_name, info.offered_qos_profiles,
                                    definition=info.definition)
        except (MessageDefinitionNotFoundError, ValueError):
            return None

    skipped = 0
    try:
        for cid, seq, log, pub, data, _info in reader.raw_messages():
            if cid not in ids:
                ids[cid] = add_topic(cid)
            if ids[cid] is None:
                skipped += 1
            else:
                writer.write(ids[cid], data, log, pub, seq)
        for cid in sorted(set(reader.channels) - set(ids)):   # topics that kept no message
            add_topic(cid)
        report = reader.report
        report.messages -= skipped
        if not writer.counts and not reader.channels:
            raise BagUnreadableError(f"nothing could be read from {mcap} "
                                     "(every file left as it was):\n" + report.describe())
        writer.custom_data["dp_walker.recovered_from"] = f"{mcap.name}.damaged"
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    counts = writer.counts
    out = RecoveryReport(str(bag_dir), str(mcap), repaired=True, messages=sum(counts.values()),
                         per_topic=counts, read=report)
    if report.ok and not force:
        tmp.unlink()
        if reader.metadata is not None:
            out.repaired = False
            return out
        writer.info["custom_data"] = custom or None   # the file itself was fine
    else:
        out.damaged_path = str(_move_aside(mcap))
        os.rename(tmp, mcap)
    if (bag_dir / METADATA_FILE).exists():
        out.metadata_damaged_path = str(_move_aside(bag_dir / METADATA_FILE))
    write_metadata_yaml(bag_dir, writer.info)
    return out
