"""Recovery scan of a ROS 2 sqlite3 bag (``.db3``): rows of ``messages`` in insertion order.

Topics and message definitions come from the ``topics`` and ``message_definitions`` tables;
the first row SQLite cannot read stops the scan. A file cut short is read from a zero-padded
copy (see :class:`_SqliteScan`).
"""

from __future__ import annotations

import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pickpoint.rgbd.sources._recover import _ScanBag, _Stop


class _SqliteScan(_ScanBag):
    """ROS 2 sqlite3 storage: rows of ``messages`` in insertion order.

    SQLite refuses a file cut short of the size its header declares ("malformed") even for
    the pages that are there, so a cut file is read from a copy padded with zeros to that
    size: the rows on the pages that survived read back, the first missing page stops it.
    """

    def __init__(self, path: Path, file: Path, kind: str, reason: str) -> None:
        self._tmp: Any = None
        self._db = self._padded(file)
        super().__init__(path, file, kind, reason)

    def _padded(self, file: Path) -> Path:
        import shutil
        import tempfile

        try:
            with file.open("rb") as f:
                head = f.read(100)
            size = file.stat().st_size
        except OSError:
            return file
        if len(head) < 100 or not head.startswith(b"SQLite format 3\0"):
            return file
        page = struct.unpack(">H", head[16:18])[0]
        page = 65536 if page == 1 else page
        declared = struct.unpack(">I", head[28:32])[0] * page
        want = max(declared, -(-size // page) * page)
        if want <= size:
            return file
        import weakref

        tmp = tempfile.mkdtemp(prefix="pickpoint-bag-")
        self._tmp = weakref.finalize(self, shutil.rmtree, tmp, True)  # removed with the object
        copy = Path(tmp) / file.name
        shutil.copyfile(file, copy)
        with copy.open("r+b") as f:
            f.truncate(want)
        return copy

    def _records(self) -> Iterator[tuple[str, int, bytes]]:
        uri = f"file:{self._db}?mode=ro&immutable=1"
        try:
            db = sqlite3.connect(uri, uri=True)
        except sqlite3.Error as exc:
            raise _Stop(f"sqlite3 cannot open it ({exc})") from None
        try:
            topics: dict[int, str] = {}
            try:
                for tid, name, msgtype in db.execute("SELECT id, name, type FROM topics"):
                    topics[tid] = name
                    self._types.setdefault(name, msgtype)
                defs = db.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions"
                ).fetchall()
            except sqlite3.Error:
                defs = []
            for msgtype, enc, text in defs:
                self._defs.setdefault(msgtype, ("idl" if enc == "ros2idl" else "msg", text))
            if not topics:
                raise _Stop("its topics table is unreadable")
            try:
                rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
            except sqlite3.Error as exc:
                raise _Stop(f"sqlite3: {exc}") from None
            while True:
                try:
                    row = rows.fetchone()
                except sqlite3.Error as exc:
                    raise _Stop(f"sqlite3: {exc}") from None
                if row is None:
                    return
                if row[0] in topics:
                    yield topics[row[0]], int(row[1]), bytes(row[2])
        finally:
            db.close()
