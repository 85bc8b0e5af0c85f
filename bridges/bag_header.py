"""The bag header record laid out as stock rosbag lays it out.

Stock rosbag (the C++ recorder and the Python API) pads the bag header record so that its
header and data take 4096 bytes, 4104 with their two length fields, and rewrites the record in
place at that size when it reindexes or appends. rosbags pads the whole record to 4096 bytes,
so on its bags that rewrite overwrote the first 8 bytes of the first chunk: `rosbag reindex`
left a bag with no messages. `stock_bag_header` moves everything after the record on by the
difference and updates the offsets that point past it (the header's `index_pos` and each
chunk info record's `chunk_pos`), so stock tools can rewrite the record safely.
"""

from __future__ import annotations

import struct
from pathlib import Path

MAGIC = b"#ROSBAG V2.0\n"
STOCK_RECORD_BODY = 4096  # header + data of the bag header record, as stock rosbag writes it
OP_CHUNK_INFO = 0x06


def _fields(header: bytes | bytearray) -> dict[bytes, int]:
    """name -> offset of its value, for the fields of a record header."""
    fields, at = {}, 0
    while at < len(header):
        (size,), at = struct.unpack_from("<I", header, at), at + 4
        name, _, _ = bytes(header[at:at + size]).partition(b"=")
        fields[name] = at + len(name) + 1
        at += size
    return fields


def stock_bag_header(path: Path) -> None:
    """Rewrite the bag at `path` (as rosbags wrote it) with the bag header record of stock size."""
    data = bytearray(path.read_bytes())
    at = len(MAGIC)
    (header_len,) = struct.unpack_from("<I", data, at)
    header = data[at + 4:at + 4 + header_len]
    (data_len,) = struct.unpack_from("<I", data, at + 4 + header_len)
    shift = STOCK_RECORD_BODY - header_len - data_len
    if shift <= 0:
        return
    rest = data[at + 8 + header_len + data_len:]
    origin = len(data) - len(rest)  # file offset of rest[0]
    index_at = _fields(header)[b"index_pos"]
    (index_pos,) = struct.unpack_from("<Q", header, index_at)
    struct.pack_into("<Q", header, index_at, index_pos + shift)
    record = index_pos - origin
    while record < len(rest):  # the connection and chunk info records after the last chunk
        (size,) = struct.unpack_from("<I", rest, record)
        fields = _fields(rest[record + 4:record + 4 + size])
        if rest[record + 4 + fields[b"op"]] == OP_CHUNK_INFO:
            pos_at = record + 4 + fields[b"chunk_pos"]
            (chunk_pos,) = struct.unpack_from("<Q", rest, pos_at)
            struct.pack_into("<Q", rest, pos_at, chunk_pos + shift)
        (body,) = struct.unpack_from("<I", rest, record + 4 + size)
        record += 8 + size + body
    padding = STOCK_RECORD_BODY - header_len
    path.write_bytes(MAGIC + struct.pack("<I", header_len) + header + struct.pack("<I", padding) + b" " * padding + rest)
