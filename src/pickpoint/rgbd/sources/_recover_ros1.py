"""Recovery scan of a ROS 1 bag (format 2.0): records and chunks walked from the start.

Records are ``<header_len><header fields><data_len><data>``; connection records (op 0x07)
give topics, types and message definitions, message records (op 0x02) the data, chunks (op
0x05, compressed or not) hold both. A chunk cut short still gives its records when it is
uncompressed. ``rosbag reindex`` repairs such a bag for ROS tools.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from io import BytesIO

from pickpoint.rgbd.sources._bagio import normalize_msgtype
from pickpoint.rgbd.sources._recover import _decompress, _read, _ScanBag, _Stop, _take

_ROS1_MAGIC = b"#ROSBAG V2.0\n"


class _Ros1Scan(_ScanBag):
    """ROS 1 bag format 2.0: records ``<header_len><header fields><data_len><data>``."""

    def _records(self) -> Iterator[tuple[str, int, bytes]]:
        conns: dict[int, str] = {}
        with self._file.open("rb") as f:
            if f.read(len(_ROS1_MAGIC)) != _ROS1_MAGIC:
                raise _Stop("not a ROS 1 bag (no '#ROSBAG V2.0' line)")
            while True:
                head = f.read(4)
                if not head:
                    return
                if len(head) < 4:
                    raise _Stop(f"record cut short at byte {f.tell()}")
                fields = _ros1_fields(_read(f, struct.unpack("<I", head)[0], "record header"))
                size = struct.unpack("<I", _read(f, 4, "record"))[0]
                data = _take(f, size)
                op = fields.get("op", b"\0")[0]
                method = fields.get("compression", b"none").decode()
                if len(data) != size:
                    if op == 0x05 and method == "none":  # the records of a cut chunk
                        yield from self._inner(BytesIO(data), conns)
                    raise _Stop(f"record cut short at byte {f.tell()}: {len(data)} of {size} bytes")
                if op == 0x05:  # chunk
                    chunk = BytesIO(_decompress(data, method, f"chunk at byte {f.tell()}"))
                    yield from self._inner(chunk, conns)
                elif op in (0x07, 0x02):
                    yield from self._record(op, fields, data, conns)

    def _inner(self, chunk: BytesIO, conns: dict[int, str]) -> Iterator[tuple[str, int, bytes]]:
        while True:
            head = chunk.read(4)
            if len(head) < 4:
                return
            fields = _ros1_fields(_read(chunk, struct.unpack("<I", head)[0], "chunk record"))
            data = _read(chunk, struct.unpack("<I", _read(chunk, 4, "chunk record"))[0], "data")
            yield from self._record(fields.get("op", b"\0")[0], fields, data, conns)

    def _record(
        self, op: int, fields: dict[str, bytes], data: bytes, conns: dict[int, str]
    ) -> Iterator[tuple[str, int, bytes]]:
        if op == 0x07:  # connection: topic in the header, type and definition in the data
            cid = struct.unpack("<I", fields["conn"])[0]
            info = _ros1_fields(data)
            topic = fields.get("topic", info.get("topic", b"")).decode()
            conns[cid] = topic
            msgtype = normalize_msgtype(info.get("type", b"").decode())
            self._types.setdefault(topic, msgtype)
            self._defs.setdefault(msgtype, ("msg", info.get("message_definition", b"").decode()))
        elif op == 0x02:  # message data
            cid = struct.unpack("<I", fields["conn"])[0]
            sec, nsec = struct.unpack("<II", fields["time"])
            if cid in conns:
                yield conns[cid], sec * 1_000_000_000 + nsec, data


def _ros1_fields(block: bytes) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    pos = 0
    while pos + 4 <= len(block):
        (n,) = struct.unpack_from("<I", block, pos)
        item = block[pos + 4 : pos + 4 + n]
        if len(item) != n or b"=" not in item:
            raise _Stop(f"malformed record header field at offset {pos}")
        key, value = item.split(b"=", 1)
        out[key.decode(errors="replace")] = value
        pos += 4 + n
    return out
