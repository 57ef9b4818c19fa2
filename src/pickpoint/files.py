"""Reading the small YAML/JSON files pickpoint takes (configs, data.yaml, hand-eye results)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError

__all__ = [
    "INCOMPLETE_MARKER",
    "check_complete",
    "check_out_folder",
    "mark_incomplete",
    "read_structured_file",
    "read_yaml",
]


def read_structured_file(path: str | Path, what: str = "file") -> Any:
    """Parse a small YAML or JSON file (JSON for ``.json``, else YAML); ``None`` when empty.

    Raises:
        FileFormatError: naming ``path`` when it is missing, a directory, unreadable, not UTF-8
            text, or not valid YAML/JSON (including nesting too deep to parse).
    """
    import json

    import yaml

    path = Path(path)
    if path.is_dir():
        raise FileFormatError(f"{path}: is a directory, expected a {what}")
    if not path.is_file():
        raise FileFormatError(f"{path}: {what} not found")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise FileFormatError(
            f"{path}: {what} is not UTF-8 text (byte {exc.start} is {raw[exc.start]:#04x})"
        ) from None
    if not text.strip():
        return None
    kind = "JSON" if path.suffix.lower() == ".json" else "YAML"
    try:
        return json.loads(text) if kind == "JSON" else yaml.safe_load(text)
    except (ValueError, yaml.YAMLError) as exc:
        detail = " ".join(str(exc).split())
        raise FileFormatError(f"{path}: {what} is not valid {kind} ({detail:.200})") from None
    except RecursionError:
        raise FileFormatError(f"{path}: {what} is nested too deeply to be {kind}") from None


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """Parse a YAML (or, for ``.json``, JSON) file; ``what`` names it in the errors.

    The same as :func:`read_structured_file`: :class:`FileFormatError` naming the path when the
    file is missing, a directory, unreadable, not UTF-8, not valid or nested too deeply.
    """
    return read_structured_file(path, what)


#: Name of the marker file a writer (``pickpoint synth``, ``pickpoint convert``) creates in its
#: output folder before the first file and removes after the last one. A folder that still has
#: it was interrupted and must not be trained on or checked as if it were complete.
INCOMPLETE_MARKER = ".pickpoint-incomplete"


def mark_incomplete(folder: str | Path, note: str) -> Path:
    """Create ``folder`` (and parents) with :data:`INCOMPLETE_MARKER` holding ``note``; a
    writer calls this before its first file and removes the marker after its last one.
    ``OSError`` propagates: each writer reports it with its own command and option."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / INCOMPLETE_MARKER
    marker.write_text(note.rstrip("\n") + "\n", encoding="utf-8")
    return marker


def check_complete(folder: str | Path, what: str = "dataset") -> None:
    """Raise :class:`FileFormatError` when ``folder`` carries :data:`INCOMPLETE_MARKER`."""
    marker = Path(folder) / INCOMPLETE_MARKER
    if marker.exists():
        raise FileFormatError(
            f"{folder}: {what} is incomplete (its writer was interrupted; {INCOMPLETE_MARKER} is "
            "still there); write it again, e.g. with --overwrite"
        )


def check_out_folder(path: str | Path, option: str = "--out") -> Path:
    """``path`` as a :class:`~pathlib.Path` once it can become an output folder; nothing is written.

    Called before minutes of work, so a bad ``--out`` is refused at once rather than at the end.

    Raises:
        FileFormatError: ``path`` is an existing file, lies below a file, or its nearest existing
            parent is not writable; the message names ``option`` and the path.
    """
    import os

    out = Path(path)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"{option} {out} exists and is not a folder")
    above = out
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise FileFormatError(f"{option} {out}: {above} is a file, so the folder cannot be made")
    if not os.access(above, os.W_OK | os.X_OK):
        raise FileFormatError(f"{option} {out}: {above} is not writable")
    return out
