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

Here: :class:`Bag`, the ``AnyReader`` way in, the type stores and :func:`open_bag`. The
recovery scans: ``_recover`` (what all scans share), ``_recover_ros1``, ``_recover_mcap``
and ``_recover_sqlite`` (one per storage format).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError

__all__ = ["Bag", "BagDamagedError", "is_bag_path", "open_bag", "storage_files"]

#: Suffixes of single-file recordings.
BAG_SUFFIXES = (".bag", ".mcap", ".db3")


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
    from pickpoint.rgbd.sources._recover_mcap import _McapScan
    from pickpoint.rgbd.sources._recover_ros1 import _Ros1Scan
    from pickpoint.rgbd.sources._recover_sqlite import _SqliteScan

    scan = {".bag": _Ros1Scan, ".mcap": _McapScan, ".db3": _SqliteScan}[files[0].suffix.lower()]
    return scan(path, files[0], kind, reason)
