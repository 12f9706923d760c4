"""MCAP records: the binary layout of https://mcap.dev/spec, encoded and decoded.

Only what a rosbag2-compatible writer and a tolerant reader need.  Every
record is ``opcode (uint8) | length (uint64) | body``; integers are little
endian, strings and byte arrays carry a uint32 length prefix, maps and arrays
a uint32 byte-length prefix.  No I/O happens here.
"""
from __future__ import annotations

import struct
import zlib
from typing import NamedTuple

from .errors import RecordError

MAGIC = b"\x89MCAP0\r\n"

# opcodes
HEADER = 0x01
FOOTER = 0x02
SCHEMA = 0x03
CHANNEL = 0x04
MESSAGE = 0x05
CHUNK = 0x06
MESSAGE_INDEX = 0x07
CHUNK_INDEX = 0x08
ATTACHMENT = 0x09
ATTACHMENT_INDEX = 0x0A
STATISTICS = 0x0B
METADATA = 0x0C
METADATA_INDEX = 0x0D
SUMMARY_OFFSET = 0x0E
DATA_END = 0x0F
KNOWN_OPCODES = frozenset(range(0x01, 0x10))

RECORD_HEADER = struct.Struct("<BQ")           # opcode, body length
MESSAGE_HEADER = struct.Struct("<BQHIQQ")      # opcode, length, channel, sequence, log, publish
MESSAGE_FIXED = 2 + 4 + 8 + 8                  # message body bytes before the data
CHUNK_FIXED = 8 + 8 + 8 + 4                    # start, end, uncompressed size, crc
FOOTER_BYTES = 9 + 8 + 8 + 4                   # footer record
MAX_UNCOMPRESSED_CHUNK = 1 << 30               # a bigger size field means corruption

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_INDEX_ENTRY = struct.Struct("<QQ")


# -- encoding -----------------------------------------------------------------
def record(opcode: int, body: bytes) -> bytes:
    return RECORD_HEADER.pack(opcode, len(body)) + body


def _str(text: str) -> bytes:
    raw = text.encode("utf-8")
    return _U32.pack(len(raw)) + raw


def _bytes(raw: bytes) -> bytes:
    return _U32.pack(len(raw)) + raw


def _str_map(items: dict) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in items.items())
    return _U32.pack(len(body)) + body


def encode_header(profile: str, library: str) -> bytes:
    return record(HEADER, _str(profile) + _str(library))


def encode_schema(schema_id: int, name: str, encoding: str, data: bytes) -> bytes:
    return record(SCHEMA, _U16.pack(schema_id) + _str(name) + _str(encoding) + _bytes(data))


def encode_channel(channel_id: int, schema_id: int, topic: str, message_encoding: str,
                   metadata: dict) -> bytes:
    return record(CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + _str(topic)
                  + _str(message_encoding) + _str_map(metadata))


def encode_chunk(start_ns: int, end_ns: int, uncompressed_size: int, crc: int,
                 compression: str, data: bytes) -> bytes:
    body = (struct.pack("<QQQI", start_ns, end_ns, uncompressed_size, crc) + _str(compression)
            + _U64.pack(len(data)))
    return RECORD_HEADER.pack(CHUNK, len(body) + len(data)) + body + data


def encode_message_index(channel_id: int, entries) -> bytes:
    """``entries``: (log_time_ns, offset in the uncompressed chunk) pairs."""
    body = b"".join(_INDEX_ENTRY.pack(t, o) for t, o in entries)
    return record(MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(len(body)) + body)


def encode_chunk_index(start_ns: int, end_ns: int, chunk_offset: int, chunk_length: int,
                       index_offsets: dict, index_length: int, compression: str,
                       compressed_size: int, uncompressed_size: int) -> bytes:
    offsets = b"".join(_U16.pack(c) + _U64.pack(o) for c, o in sorted(index_offsets.items()))
    return record(CHUNK_INDEX, struct.pack("<QQQQ", start_ns, end_ns, chunk_offset, chunk_length)
                  + _U32.pack(len(offsets)) + offsets + _U64.pack(index_length) + _str(compression)
                  + struct.pack("<QQ", compressed_size, uncompressed_size))


def encode_statistics(message_count: int, schema_count: int, channel_count: int,
                      metadata_count: int, chunk_count: int, start_ns: int, end_ns: int,
                      channel_counts: dict) -> bytes:
    counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in sorted(channel_counts.items()))
    return record(STATISTICS, struct.pack("<QHIIIIQQ", message_count, schema_count, channel_count,
                                          0, metadata_count, chunk_count, start_ns, end_ns)
                  + _U32.pack(len(counts)) + counts)


def encode_metadata(name: str, items: dict) -> bytes:
    return record(METADATA, _str(name) + _str_map(items))


def encode_metadata_index(offset: int, length: int, name: str) -> bytes:
    return record(METADATA_INDEX, struct.pack("<QQ", offset, length) + _str(name))


def encode_summary_offset(opcode: int, start: int, length: int) -> bytes:
    return record(SUMMARY_OFFSET, struct.pack("<BQQ", opcode, start, length))


def encode_data_end(crc: int) -> bytes:
    return record(DATA_END, _U32.pack(crc))


def footer_prefix(summary_start: int, summary_offset_start: int) -> bytes:
    """The footer up to (not including) its CRC: the summary CRC covers these bytes."""
    return RECORD_HEADER.pack(FOOTER, 20) + struct.pack("<QQ", summary_start, summary_offset_start)


# -- decoding -----------------------------------------------------------------
class _Cursor:
    """Bounds-checked little-endian reads from a bytes-like body."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf, pos: int = 0, end: int | None = None):
        self.buf = buf
        self.pos = pos
        self.end = len(buf) if end is None else end

    def take(self, n: int):
        if n < 0 or self.pos + n > self.end:
            raise RecordError(f"field of {n} bytes runs past the end of its record")
        out = self.buf[self.pos:self.pos + n]
        self.pos += n
        return out

    def u8(self) -> int:
        return self.take(1)[0]

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        try:
            return bytes(self.take(self.u32())).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise RecordError(f"string is not UTF-8: {exc}") from None

    def raw(self) -> bytes:
        return bytes(self.take(self.u32()))

    def str_map(self) -> dict:
        length = self.u32()
        sub = _Cursor(self.buf, self.pos, self.pos + length)
        if sub.end > self.end:
            raise RecordError("map runs past the end of its record")
        out = {}
        while sub.pos < sub.end:
            key = sub.string()
            out[key] = sub.string()
        self.pos = sub.end
        return out


class Schema(NamedTuple):
    id: int
    name: str
    encoding: str
    data: bytes


class Channel(NamedTuple):
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict


class ChunkHeader(NamedTuple):
    start_ns: int
    end_ns: int
    uncompressed_size: int
    crc: int
    compression: str
    data_offset: int      # offset of the compressed data inside the record body
    compressed_size: int


class Statistics(NamedTuple):
    message_count: int
    schema_count: int
    channel_count: int
    attachment_count: int
    metadata_count: int
    chunk_count: int
    start_ns: int
    end_ns: int
    channel_counts: dict


def decode_header(body) -> tuple:
    c = _Cursor(body)
    return c.string(), c.string()


def decode_schema(body) -> Schema:
    c = _Cursor(body)
    return Schema(c.u16(), c.string(), c.string(), c.raw())


def decode_channel(body) -> Channel:
    c = _Cursor(body)
    return Channel(c.u16(), c.u16(), c.string(), c.string(), c.str_map())


def decode_message(body) -> tuple:
    """(channel_id, sequence, log_time_ns, publish_time_ns, data bytes)."""
    if len(body) < MESSAGE_FIXED:
        raise RecordError(f"message record of {len(body)} bytes is shorter than {MESSAGE_FIXED}")
    cid, seq, log, pub = struct.unpack_from("<HIQQ", body, 0)
    return cid, seq, log, pub, bytes(body[MESSAGE_FIXED:])


def decode_chunk_header(body) -> ChunkHeader:
    c = _Cursor(body)
    start, end, usize, crc = c.u64(), c.u64(), c.u64(), c.u32()
    compression = c.string()
    csize = c.u64()
    if c.pos + csize != len(body):
        raise RecordError(f"chunk says {csize} compressed bytes, record holds {len(body) - c.pos}")
    if usize > MAX_UNCOMPRESSED_CHUNK:
        raise RecordError(f"chunk claims {usize} uncompressed bytes")
    return ChunkHeader(start, end, usize, crc, compression, c.pos, csize)


def decode_message_index(body) -> tuple:
    c = _Cursor(body)
    cid = c.u16()
    raw = c.take(c.u32())
    if len(raw) % 16:
        raise RecordError("message index entries are not 16 bytes each")
    return cid, list(_INDEX_ENTRY.iter_unpack(raw))


def decode_statistics(body) -> Statistics:
    c = _Cursor(body)
    fixed = struct.unpack("<QHIIIIQQ", c.take(42))
    raw = c.take(c.u32())
    counts = {cid: n for cid, n in struct.iter_unpack("<HQ", raw)} if len(raw) % 10 == 0 else {}
    return Statistics(*fixed, counts)


def decode_metadata(body) -> tuple:
    c = _Cursor(body)
    return c.string(), c.str_map()


def decode_footer(body) -> tuple:
    if len(body) != 20:
        raise RecordError("footer body is not 20 bytes")
    return struct.unpack("<QQI", body)


def _zstd():
    import zstandard  # imported lazily: only chunked bags need it
    return zstandard


def compressor(compression: str, level: int = 3):
    """A bytes -> bytes function for ``compression`` ('' or 'zstd')."""
    if compression in ("", "none"):
        return lambda data: data
    if compression == "zstd":
        return _zstd().ZstdCompressor(level=level, write_content_size=True).compress
    raise ValueError(f"unsupported chunk compression {compression!r}: use 'zstd' or ''")


def decompress(compression: str, data, uncompressed_size: int) -> bytes:
    """Decompress chunk data; RecordError if it is damaged."""
    try:
        if compression == "":
            out = bytes(data)
        elif compression == "zstd":
            out = _zstd().ZstdDecompressor().decompress(bytes(data), max_output_size=uncompressed_size)
        elif compression == "lz4":
            import lz4.frame
            out = lz4.frame.decompress(bytes(data))
        else:
            raise RecordError(f"unsupported chunk compression {compression!r}")
    except RecordError:
        raise
    except Exception as exc:  # zstd/lz4 raise their own error classes on damaged frames
        raise RecordError(f"{compression} data does not decompress: {exc}") from None
    if len(out) != uncompressed_size:
        raise RecordError(f"chunk decompresses to {len(out)} bytes, header says {uncompressed_size}")
    return out


def check_crc(data: bytes, crc: int) -> None:
    if crc and zlib.crc32(data) != crc:
        raise RecordError("chunk CRC mismatch")


def iter_chunk_records(data: bytes):
    """(opcode, body) for each record inside uncompressed chunk data; RecordError on damage."""
    pos, end = 0, len(data)
    while pos < end:
        if end - pos < 9:
            raise RecordError("chunk ends inside a record header")
        op, length = RECORD_HEADER.unpack_from(data, pos)
        pos += 9
        if length > end - pos:
            raise RecordError("record runs past the end of its chunk")
        yield op, memoryview(data)[pos:pos + length]
        pos += length
