"""Recovery scan of an MCAP file: ``<opcode u8><length u64><content>`` records walked in order.

Schema (0x03) and channel (0x04) records give types and definitions, message records (0x05)
the data, chunks (0x06) hold them (compressed or not); the footer or data end stops the walk.
A chunk cut short still gives its records when it is uncompressed. ``mcap recover`` repairs
such a file for other tools.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from io import BytesIO
from typing import Any, BinaryIO

from pickpoint.rgbd.sources._recover import _decompress, _read, _ScanBag, _Stop, _take

_MCAP_MAGIC = b"\x89MCAP0\r\n"


class _McapScan(_ScanBag):
    """MCAP: ``<opcode u8><length u64><content>`` records, messages inside chunks or not."""

    def _records(self) -> Iterator[tuple[str, int, bytes]]:
        self._schemas: dict[int, tuple[str, str, str]] = {}
        self._channels: dict[int, str] = {}
        with self._file.open("rb") as f:
            if f.read(8) != _MCAP_MAGIC:
                raise _Stop("not an MCAP file (bad magic)")
            yield from self._walk(f, top=True)

    def _walk(self, f: BinaryIO, top: bool) -> Iterator[tuple[str, int, bytes]]:
        while True:
            op = f.read(1)
            if not op:
                return
            (length,) = struct.unpack("<Q", _read(f, 8, "record length"))
            body = _take(f, length)
            if len(body) != length:
                if op[0] == 0x06 and top:  # a cut chunk: its uncompressed records, if any
                    yield from self._cut_chunk(body)
                raise _Stop(f"record 0x{op[0]:02x} cut short: {len(body)} of {length} bytes")
            if op[0] == 0x03:  # schema
                sid, name, enc, data, _ = _mcap_fields(body, "H", "s", "s", "b")
                self._schemas[sid] = (name, enc, data.decode(errors="replace"))
            elif op[0] == 0x04:  # channel
                cid, sid, topic, _, _ = _mcap_fields(body, "H", "H", "s", "s")
                self._channels[cid] = topic
                name, enc, text = self._schemas.get(sid, ("", "", ""))
                self._types.setdefault(topic, name)
                if name:
                    self._defs.setdefault(name, ("idl" if enc == "ros2idl" else "msg", text))
            elif op[0] == 0x05:  # message
                if len(body) < 22:
                    raise _Stop(f"message record of {len(body)} bytes")
                cid, _, log_time, _ = struct.unpack_from("<HIQQ", body, 0)
                if cid in self._channels:
                    yield self._channels[cid], log_time, body[22:]
            elif op[0] == 0x06 and top:  # chunk
                if len(body) < 32:
                    raise _Stop(f"chunk record of {len(body)} bytes")
                pos = 28
                (clen,) = struct.unpack_from("<I", body, pos)
                method = body[pos + 4 : pos + 4 + clen].decode(errors="replace")
                pos += 4 + clen
                (rlen,) = struct.unpack_from("<Q", body, pos)
                records = body[pos + 8 : pos + 8 + rlen]
                if len(records) != rlen:
                    raise _Stop("chunk records cut short")
                yield from self._walk(BytesIO(_decompress(records, method, "chunk")), top=False)
            elif op[0] in (0x02, 0x0F) and top:  # footer / data end: the summary follows
                return

    def _cut_chunk(self, body: bytes) -> Iterator[tuple[str, int, bytes]]:
        try:
            (clen,) = struct.unpack_from("<I", body, 28)
            if clen:  # compressed: nothing can be salvaged
                return
            yield from self._walk(BytesIO(body[28 + 4 + 8 :]), top=False)
        except struct.error:
            return


def _mcap_fields(body: bytes, *kinds: str) -> list[Any]:
    """Leading fields of an MCAP record (H: u16, s: string, b: u32-prefixed bytes); the rest
    of ``body`` last."""
    out: list[Any] = []
    pos = 0
    try:
        for kind in kinds:
            if kind == "H":
                out.append(struct.unpack_from("<H", body, pos)[0])
                pos += 2
            else:
                (n,) = struct.unpack_from("<I", body, pos)
                value = body[pos + 4 : pos + 4 + n]
                out.append(value.decode(errors="replace") if kind == "s" else value)
                pos += 4 + n
    except struct.error as exc:
        raise _Stop(f"malformed record ({exc})") from None
    out.append(body[pos:])
    return out
