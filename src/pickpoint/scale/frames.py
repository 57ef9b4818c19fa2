"""Frame references for :func:`pickpoint.scale.detect_ray`: what to process, as paths, not pixels.

A source becomes a list of :class:`~pickpoint.rgbd.sources.FrameSpec` (frame id, colour path,
depth path or None) and then a small Arrow table (:func:`frame_schema`) that Ray Data splits into
blocks. Only paths travel through Ray's object store; each actor reads its frames itself.

Sources (docs/scale.md, "Inputs"):

* a folder, or a single image: paired exactly as ``pickpoint detect`` pairs them, by
  :func:`pickpoint.rgbd.sources.discover` (``<stem>_color``/``<stem>_depth``, ``color/`` +
  ``depth/``, a synth dataset root, 4-channel RGB-D PNGs), with its ``rig.yaml``;
* a Parquet manifest (``*.parquet``) with a ``color`` column and optional ``depth`` and
  ``frame_id`` columns (:data:`MANIFEST_COLUMNS`); relative paths are relative to the manifest;
* a list of entries: a folder (discovered as above), a colour file (paired with its depth file
  by discovering its folder, else taken alone: a 4-channel PNG or a colour-only image), or a
  ``(colour, depth)`` pair. Entries are local paths or ``file://`` URIs (:func:`local_path`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.rgbd.sources import FrameSpec, discover

__all__ = [
    "MANIFEST_COLUMNS",
    "SUPPORTED_SCHEMES",
    "frame_schema",
    "frame_specs",
    "frame_table",
    "local_path",
]

#: Columns of a Parquet manifest: ``color`` (required), ``depth`` and ``frame_id`` (optional;
#: the frame id defaults to the colour file's stem less a ``_color`` suffix, as in a folder).
MANIFEST_COLUMNS = ("color", "depth", "frame_id")
#: URI schemes read by the actors (plus plain paths): every worker opens the file itself.
SUPPORTED_SCHEMES = ("file",)


def frame_schema() -> Any:
    """The ``pyarrow.Schema`` of :func:`frame_table` (pyarrow is imported on first use)."""
    import pyarrow as pa

    return pa.schema([("index", pa.int64()), ("frame_id", pa.string()),
                      ("color", pa.string()), ("depth", pa.string())])  # fmt: skip


def local_path(text: str | Path, where: str) -> Path:
    """The local path of ``text``: a plain path or a ``file://`` URI (``file:///data/a.png``,
    ``file://localhost/data/a.png``); ``where`` names the entry in the error.

    Raises:
        ConfigError: another scheme (``s3://``, ``gs://``, ``http://``...): the actors decode
            with OpenCV from paths every worker can open, so remote archives are mounted or
            copied first (docs/scale.md, "Inputs").
    """
    from urllib.parse import unquote, urlsplit
    from urllib.request import url2pathname

    if isinstance(text, Path):
        return text
    parts = urlsplit(str(text))
    if not parts.scheme or len(parts.scheme) == 1:  # a plain path (or a Windows drive letter)
        return Path(text)
    if parts.scheme.lower() == "file":
        if parts.netloc not in ("", "localhost"):
            raise ConfigError(
                f"{where}: {text!r}: file:// URIs must name a local file (file:///path or "
                f"file://localhost/path), not host {parts.netloc!r}"
            )
        return Path(url2pathname(unquote(parts.path)))
    raise ConfigError(
        f"{where}: {text!r}: the {parts.scheme}:// scheme is not supported; pickpoint.scale "
        "reads local paths and file:// URIs that every Ray worker can open (a local disk or a "
        "shared mount); mount or copy remote archives (s3://, gs://, http://) first"
    )


#: recordings and cameras: ``pickpoint detect --engine local`` reads them
_RECORDINGS = (".bag", ".mcap", ".db3")


def _not_a_recording(path: Path) -> None:
    if (path.suffix.lower() in _RECORDINGS or (path / "metadata.yaml").is_file()
            or str(path).startswith("realsense")):  # fmt: skip
        raise ConfigError(
            f"source {path}: recordings and cameras are read frame by frame by the local engine "
            "(pickpoint detect --engine local); pickpoint.scale reads image files (a folder, a "
            "list or a Parquet manifest)"
        )


def _must_exist(path: Path, what: str, where: str) -> Path:
    if not path.is_file():
        state = "is not a file" if path.exists() else "not found"
        raise FileFormatError(f"{where}: {what} file {path} {state}")
    return path


def _from_list(entries: Sequence[Any]) -> tuple[list[FrameSpec], set[Path]]:
    specs: list[FrameSpec] = []
    rigs: set[Path] = set()
    folders: dict[Path, dict[Path, FrameSpec]] = {}  # discovered parents, colour -> spec
    for i, entry in enumerate(entries):
        where = f"sources[{i}]"
        if isinstance(entry, tuple | list):
            if len(entry) != 2:
                raise ConfigError(f"{where}: expected a path or a (colour, depth) pair, got "
                                  f"{len(entry)} items")  # fmt: skip
            color = _must_exist(local_path(entry[0], where), "colour", where)
            depth = _must_exist(local_path(entry[1], where), "depth", where)
            specs += discover(color, depth)[0]
            continue
        path = local_path(entry, where)
        if path.is_dir():
            found, rig = discover(path)
            specs += found
            rigs.update([rig] if rig else [])
            continue
        _must_exist(path, "frame", where)
        parent = path.parent.resolve()
        if parent not in folders:
            try:  # the folder's own pairing (the same rules as a folder source)
                found, rig = discover(parent)
                folders[parent] = {s.color.resolve(): s for s in found}
                rigs.update([rig] if rig else [])
            except FileFormatError:
                folders[parent] = {}
        spec = folders[parent].get(path.resolve())
        specs += [spec] if spec is not None else discover(path)[0]
    return specs, rigs


def _from_manifest(path: Path) -> list[FrameSpec]:
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:  # pyarrow's ArrowInvalid is a ValueError
        raise FileFormatError(f"{path}: not a readable Parquet manifest ({exc})") from None
    names = table.column_names
    if "color" not in names:
        raise FileFormatError(
            f"{path}: manifest has no 'color' column (columns: {', '.join(names) or 'none'}); "
            "expected 'color' (colour image path), optional 'depth' and 'frame_id'"
        )
    n = table.num_rows
    color = table.column("color").to_pylist()
    depth = table.column("depth").to_pylist() if "depth" in names else [None] * n
    fids = table.column("frame_id").to_pylist() if "frame_id" in names else [None] * n
    specs = []
    for i, (c, d, fid) in enumerate(zip(color, depth, fids, strict=True)):
        where = f"{path} row {i}"
        if not isinstance(c, str) or not c:
            raise FileFormatError(f"{where}: 'color' must be a path, got {c!r}")
        cp = local_path(c, where)
        cp = _must_exist(cp if cp.is_absolute() else path.parent / cp, "colour", where)
        dp = None
        if d is not None and d != "":
            dp = local_path(d, where)
            dp = _must_exist(dp if dp.is_absolute() else path.parent / dp, "depth", where)
        if fid is not None and (not isinstance(fid, str) or not fid):
            raise FileFormatError(f"{where}: 'frame_id' must be a non-empty string, got {fid!r}")
        stem = cp.stem[: -len("_color")] if cp.stem.endswith("_color") else cp.stem
        specs.append(FrameSpec(fid or stem, cp, dp))
    if not specs:
        raise FileFormatError(f"{path}: the manifest has no rows")
    return specs


def frame_specs(sources: Any) -> tuple[list[FrameSpec], Path | None]:
    """The frames of ``sources`` in processing order, and the ``rig.yaml`` found with them.

    ``sources``: a folder or image path (str, :class:`~pathlib.Path` or ``file://`` URI), a
    ``.parquet`` manifest, or a list of entries (module docstring). Folders keep
    :func:`~pickpoint.rgbd.sources.discover`'s sorted order; lists and manifests their own.

    Raises:
        ConfigError: an unsupported URI scheme, a malformed list entry, or frames from folders
            with different ``rig.yaml`` files (pass ``rig=`` to choose).
        FileFormatError: a missing file or folder, a manifest without a ``color`` column, no
            frames, or two frames with the same id (their rows could not be told apart).
    """
    rigs: set[Path] = set()
    if isinstance(sources, str | Path):
        path = local_path(sources, "source")
        if path.suffix.lower() == ".parquet" and path.is_file():
            specs = _from_manifest(path)
            beside = path.parent / "rig.yaml"
            rigs.update([beside] if beside.is_file() else [])
        else:
            _not_a_recording(path)
            specs, rig = discover(path)
            rigs.update([rig] if rig else [])
    elif isinstance(sources, Iterable):
        entries = list(sources)
        if not entries:
            raise FileFormatError("sources: the list of frames is empty")
        specs, rigs = _from_list(entries)
    else:
        raise ConfigError(f"sources: expected a path, a URI or a list of them, got "
                          f"{type(sources).__name__}")  # fmt: skip
    seen: dict[str, FrameSpec] = {}
    for s in specs:
        if s.frame_id in seen:
            raise FileFormatError(
                f"two frames with id {s.frame_id!r}: {seen[s.frame_id].color} and {s.color}; "
                "frame ids must be unique (give a 'frame_id' column in a manifest)"
            )
        seen[s.frame_id] = s
    if len(rigs) > 1:
        raise ConfigError(
            f"the frames come with different rig files ({', '.join(sorted(map(str, rigs)))}); "
            "pass rig= (--rig) to choose one"
        )
    return specs, next(iter(rigs), None)


def frame_table(specs: Sequence[FrameSpec]) -> Any:
    """A ``pyarrow.Table`` of :func:`frame_schema`: ``index`` (int64, position in the input),
    ``frame_id``, ``color`` and ``depth`` (string; depth null for single-file frames)."""
    import pyarrow as pa

    return pa.table(
        {
            "index": list(range(len(specs))),
            "frame_id": [s.frame_id for s in specs],
            "color": [str(s.color) for s in specs],
            "depth": [None if s.depth is None else str(s.depth) for s in specs],
        },
        schema=frame_schema(),
    )
