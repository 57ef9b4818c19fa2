"""Raw message access to ROS 1 bags, ROS 2 bags (sqlite3, mcap) and MCAP files.

Two ways in, one shape out (:class:`Bag`: topics, a message stream of ``(topic, log_time_ns,
raw bytes)``, and a deserialiser):

* the normal way, ``rosbags.highlevel.AnyReader`` (indexed files, as a recorder closes them);
* a recovery scan for files whose index or footer is missing or damaged - the file a recorder
  leaves behind when it is killed, or a copy cut short. ``rosbags`` refuses those at open, so
  the records are walked here from the start of the file (ROS 1 bag format 2.0 records and
  chunks; MCAP records and chunks; SQLite rows in insertion order) until the first one that
  cannot be read. Everything before it is used; the damage is raised as a
  :class:`BagDamagedError` when the stream gets there, naming the file.

Message types are deserialised with the definitions the recording carries (as ``AnyReader``
does), or with rosbags' ROS 1 Noetic / ROS 2 Humble type stores when it carries none.
"""

from __future__ import annotations

import sqlite3
import struct
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

from pickpoint.errors import FileFormatError

__all__ = ["Bag", "BagDamagedError", "is_bag_path", "open_bag", "storage_files"]

#: Suffixes of single-file recordings.
BAG_SUFFIXES = (".bag", ".mcap", ".db3")
_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagDamagedError(FileFormatError):
    """A recording cannot be read past some point (truncated, index missing, bytes damaged)."""


@dataclass(frozen=True)
class Topic:
    """One topic of a recording: name, message type (``pkg/msg/Type``) and message count."""

    name: str
    msgtype: str
    count: int


def storage_files(folder: Path) -> list[Path]:
    """The ``.db3`` / ``.mcap`` files of a ROS 2 bag folder, sorted."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in (".db3", ".mcap"))


def is_bag_path(path: Path) -> bool:
    """True for a ``.bag``/``.mcap``/``.db3`` file, a folder with ``metadata.yaml``, or a folder
    holding only ROS 2 storage files (a bag whose ``metadata.yaml`` a crashed recorder never
    wrote)."""
    if path.is_file():
        return path.suffix.lower() in BAG_SUFFIXES
    if not path.is_dir():
        return False
    if (path / "metadata.yaml").is_file():
        return True
    return bool(storage_files(path)) and not any(
        p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
        for p in path.iterdir()
    )


def normalize_msgtype(name: str) -> str:
    """``sensor_msgs/Image`` (ROS 1) -> ``sensor_msgs/msg/Image``."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _default_store(is2: bool) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE if is2 else Stores.ROS1_NOETIC)


def _store_from_definitions(defs: dict[str, tuple[str, str]], is2: bool) -> Any:
    """A typestore from ``{msgtype: (format 'msg'|'idl', text)}``; rosbags' default store of the
    ROS version when the recording carries no definitions (as ``AnyReader`` does)."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    typs: dict[str, Any] = {}
    for msgtype, (fmt, text) in defs.items():
        if not text.strip():
            continue
        try:
            if fmt == "msg":
                typs.update(get_types_from_msg(text, msgtype))
            else:
                sep = "=" * 80 + "\n"
                parts = text.split(sep)[1:] if text.startswith(f"{sep}IDL: ") else [text]
                for part in parts:
                    idl = part.split("\n", 1)[1] if part.startswith("IDL: ") else part
                    typs.update(get_types_from_idl(idl))
        except Exception:  # noqa: BLE001 - an unparsable definition: fall back to the default
            continue
    if not typs:
        return _checked_store(_default_store(is2), is2)
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(typs)
    except Exception:  # noqa: BLE001 - inconsistent definitions: use the default store
        return _checked_store(_default_store(is2), is2)
    return _checked_store(store, is2)


def _checked_store(store: Any, is2: bool) -> Any:
    """``store``, unless a type pickpoint reads is defined there otherwise than in rosbags'
    standard store of the ROS version (a damaged definition): then the standard store (with
    ``tf2_msgs/TFMessage``, which ROS 1 Noetic's lacks)."""
    from rosbags.typesys import get_types_from_msg

    default = _default_store(is2)
    if "tf2_msgs/msg/TFMessage" not in default.fielddefs:
        default.register(get_types_from_msg(_TF_MSG, "tf2_msgs/msg/TFMessage"))
    for name in _CONSUMED:
        if name in store.fielddefs:
            try:
                same = store.generate_msgdef(name)[1] == default.generate_msgdef(name)[1]
            except Exception:  # noqa: BLE001 - a definition that cannot even be printed
                same = False
            if not same:
                return default
    return store


_TF_MSG = "geometry_msgs/TransformStamped[] transforms\n"
#: The message types the frame source deserialises.
_CONSUMED = (
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/msg/CameraInfo",
    "tf2_msgs/msg/TFMessage",
)


class Bag:
    """A recording opened for reading: :attr:`topics`, :meth:`messages`, :meth:`deserialize`.

    Attributes:
        path: the file or folder given.
        kind: "ROS 1 bag", "ROS 2 bag (sqlite3)", "ROS 2 bag (mcap)" or "MCAP file".
        is2: ROS 2 (CDR) serialisation, else ROS 1.
        topics: ``{name: Topic}``.
        recovered: why the file was read by a recovery scan (its index or footer is missing or
            damaged), else None.
    """

    path: Path
    kind: str
    is2: bool
    topics: dict[str, Topic]
    recovered: str | None = None
    _store: Any

    def messages(
        self, topics: Iterable[str], start: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log_time_ns, raw)`` of ``topics`` (log times >= ``start``), in the
        recording's order; raises :class:`BagDamagedError` where the file cannot be read on."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the files (a no-op for scans, which open them per stream)."""

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """The message object of ``raw`` (rosbags dataclass; arrays as numpy views)."""
        if self.is2:
            return self._store.deserialize_cdr(raw, msgtype)
        return self._store.deserialize_ros1(raw, msgtype)

    def damage(self, exc: BaseException | str, read: int | None = None) -> BagDamagedError:
        detail = " ".join(str(exc).split()) or type(exc).__name__
        after = f" after {read} message(s)" if read is not None else ""
        return BagDamagedError(
            f"{self.path}: the {self.kind} cannot be read on{after} ({detail}); the messages "
            f"before the damage were used. {_REPAIR[self.kind]}"
        )


_REPAIR = {
    "ROS 1 bag": "`rosbag reindex` repairs an unindexed bag",
    "ROS 2 bag (sqlite3)": "`ros2 bag reindex` rebuilds metadata.yaml; sqlite3's `.recover` "
    "salvages a damaged database",
    "ROS 2 bag (mcap)": "`mcap recover` repairs a truncated MCAP file",
    "MCAP file": "`mcap recover` repairs a truncated MCAP file",
}


class _RosbagsBag(Bag):
    """An indexed recording read by ``rosbags.highlevel.AnyReader``.

    One reader stays open for the object's life (opening parses metadata and message
    definitions, some 10-30 ms); a stream started while another is running gets a reader of
    its own. :meth:`close` (or garbage collection) closes it.
    """

    def __init__(self, path: Path, files: list[Path], kind: str) -> None:
        import weakref

        self.path, self._files, self.kind = path, files, kind
        self.is2 = kind != "ROS 1 bag"
        self._reader = self._open()
        self._busy = False
        self._finalizer = weakref.finalize(self, _close_quietly, self._reader)
        self._store = _checked_store(self._reader.typestore, self.is2)
        self.topics = {
            name: Topic(name, info.msgtype or "", int(info.msgcount))
            for name, info in self._reader.topics.items()
        }

    def _open(self) -> Any:
        from rosbags.highlevel import AnyReader

        reader = AnyReader(self._files, default_typestore=_default_store(self.is2))
        reader.open()
        return reader

    def close(self) -> None:
        """Close the recording's files."""
        self._finalizer()

    def messages(
        self, topics: Iterable[str], start: int | None = None
    ) -> Iterator[tuple[str, int, bytes]]:
        wanted = set(topics)
        read = 0
        shared = not self._busy and self._finalizer.alive
        try:
            reader = self._reader if shared else self._open()
        except Exception as exc:  # noqa: BLE001 - opened fine before: the file changed
            raise self.damage(exc, 0) from None
        self._busy = self._busy or shared
        try:
            conns = [c for c in reader.connections if c.topic in wanted]
            if not conns:  # rosbags reads every topic for an empty selection
                return
            stream = reader.messages(connections=conns, start=start)
            while True:
                try:
                    conn, t, raw = next(stream)
                except StopIteration:
                    return
                except Exception as exc:  # noqa: BLE001 - any failure of the reader is damage
                    raise self.damage(exc, read) from None
                read += 1
                yield conn.topic, t, raw
        finally:
            if shared:
                self._busy = False
            else:
                _close_quietly(reader)


def _close_quietly(reader: Any) -> None:
    try:
        reader.close()
    except Exception:  # noqa: BLE001, S110 - already closed
        pass


# ---- recovery scans ------------------------------------------------------------------------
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


def open_bag(path: str | Path) -> Bag:
    """Open a recording; fall back to a recovery scan when its index or footer is unreadable.

    Args:
        path: a ROS 1 ``.bag``, a ROS 2 bag folder (``metadata.yaml`` + ``.db3``/``.mcap``), a
            folder with only ``.db3``/``.mcap`` files (no ``metadata.yaml``), or a single
            ``.mcap``/``.db3`` file.

    Raises:
        FileFormatError: no such path, not a recording, or nothing readable in it.
    """
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"{path}: recording not found")
    if path.is_dir():
        files = storage_files(path)
        if not files:
            raise FileFormatError(f"{path}: a ROS 2 bag folder without .db3 or .mcap files")
        mcap = files[0].suffix == ".mcap"
        kind = "ROS 2 bag (mcap)" if mcap else "ROS 2 bag (sqlite3)"
        targets = [path] if (path / "metadata.yaml").is_file() else files
    else:
        suffix = path.suffix.lower()
        kind = {".bag": "ROS 1 bag", ".mcap": "MCAP file", ".db3": "ROS 2 bag (sqlite3)"}.get(
            suffix, ""
        )
        if not kind:
            raise FileFormatError(f"{path}: not a recording (.bag, .mcap, .db3 or a bag folder)")
        files = targets = [path]
    try:
        return _RosbagsBag(path, targets, kind)
    except Exception as exc:  # noqa: BLE001 - rosbags' errors are plain exceptions of many kinds
        reason = " ".join(str(exc).split()) or type(exc).__name__
    if len(files) != 1:
        raise FileFormatError(f"{path}: not a readable {kind} ({reason})")
    scan = {".bag": _Ros1Scan, ".mcap": _McapScan, ".db3": _SqliteScan}[files[0].suffix.lower()]
    return scan(path, files[0], kind, reason)
