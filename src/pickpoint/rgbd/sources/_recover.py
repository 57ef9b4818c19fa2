"""Recovery scans of damaged recordings: what the ROS 1, MCAP and SQLite scans share.

A recording whose index or footer is missing or damaged (the file a recorder leaves behind when
it is killed, or a copy cut short) is refused by ``rosbags`` at open; a scan walks its records
from the start of the file until the first one that cannot be read (:class:`_Stop`). Everything
before it is used; the damage is raised as a
:class:`~pickpoint.rgbd.sources._bagio.BagDamagedError` when the stream gets there.
:class:`_ScanBag` is the :class:`~pickpoint.rgbd.sources._bagio.Bag` of a scan; ``_take``,
``_read`` and ``_decompress`` read bounded, possibly cut, records and chunks.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from pickpoint.errors import FileFormatError
from pickpoint.rgbd.sources._bagio import Bag, BagDamagedError, Topic, _store_from_definitions


class _ScanBag(Bag):
    """A recording read by walking its records (no index needed); see the module docstring."""

    def __init__(self, path: Path, file: Path, kind: str, reason: str) -> None:
        self.path, self._file, self.kind, self.recovered = path, file, kind, reason
        self.is2 = kind != "ROS 1 bag"
        counts: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._defs: dict[str, tuple[str, str]] = {}
        self._end: BagDamagedError | None = None
        read = 0
        try:
            for topic, _, _ in self._checked():
                counts[topic] = counts.get(topic, 0) + 1
                read += 1
        except _Stop as stop:
            self._end = self.damage(stop.reason, read)
        if not read:
            raise FileFormatError(
                f"{path}: not a readable {kind}: {reason}; and no message could be recovered "
                f"from its records ({self._end or 'none found'})"
            )
        self._store = _store_from_definitions(self._defs, self.is2)
        self.topics = {
            t: Topic(t, self._types.get(t, ""), counts.get(t, 0)) for t in sorted(self._types)
        }

    def messages(
        self, topics: Iterable[str], start: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        wanted = set(topics)
        read = 0
        try:
            for topic, t, raw in self._checked():
                read += 1
                if topic in wanted and (start is None or t >= start):
                    yield topic, t, raw
        except _Stop as stop:
            raise self.damage(stop.reason, read) from None

    def _records(self) -> Iterator[tuple[str, int, bytes]]:
        raise NotImplementedError

    def _checked(self) -> Iterator[tuple[str, int, bytes]]:
        """:meth:`_records`, with any failure to parse a damaged record turned into
        :class:`_Stop` at that record."""
        records = self._records()
        while True:
            try:
                item = next(records)
            except StopIteration:
                return
            except _Stop:
                raise
            except Exception as exc:  # noqa: BLE001 - a damaged record, whatever it broke
                raise _Stop(f"malformed record ({type(exc).__name__}: {exc})") from None
            yield item


class _Stop(Exception):
    """Raised by a scan at the first record it cannot read."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _take(f: BinaryIO, n: int) -> bytes:
    """Up to ``n`` bytes, never more than the file has left (a damaged length field can say
    2**64; reading that would try to allocate it)."""
    pos = f.tell()
    end = f.seek(0, 2)
    f.seek(pos)
    return f.read(max(0, min(n, end - pos)))


def _read(f: BinaryIO, n: int, what: str) -> bytes:
    data = _take(f, n)
    if len(data) != n:
        raise _Stop(f"{what} cut short at byte {f.tell()}: {len(data)} of {n} bytes")
    return data


def _decompress(data: bytes, method: str, where: str) -> bytes:
    try:
        if method in ("", "none"):
            return data
        if method == "lz4":
            from lz4.frame import decompress

            return decompress(data)
        if method == "bz2":
            import bz2

            return bz2.decompress(data)
        if method == "zstd":
            if sys.version_info >= (3, 14):  # pragma: no cover
                from compression import zstd
            else:
                from backports import zstd
            return zstd.decompress(data)
    except Exception as exc:  # noqa: BLE001 - a damaged chunk
        raise _Stop(f"{where} does not decompress ({type(exc).__name__}: {exc})") from None
    raise _Stop(f"{where} uses the unsupported compression {method!r}")
