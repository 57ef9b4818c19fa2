"""Reading the small YAML/JSON files pickpoint takes (configs, data.yaml, hand-eye results)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError

__all__ = ["INCOMPLETE_MARKER", "check_complete", "read_yaml"]


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """Parse a YAML (or JSON, a YAML subset) file; ``what`` names it in the errors.

    Raises :class:`FileFormatError` naming the path when the file is missing, unreadable or
    not valid YAML.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path}: {what} not found")
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read {what} ({exc})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise FileFormatError(f"{path}: not valid YAML ({exc})") from None


#: Name of the marker file a writer (``pickpoint synth``, ``pickpoint convert``) creates in its
#: output folder before the first file and removes after the last one. A folder that still has
#: it was interrupted and must not be trained on or checked as if it were complete.
INCOMPLETE_MARKER = ".pickpoint-incomplete"


def check_complete(folder: str | Path, what: str = "dataset") -> None:
    """Raise :class:`FileFormatError` when ``folder`` carries :data:`INCOMPLETE_MARKER`."""
    marker = Path(folder) / INCOMPLETE_MARKER
    if marker.exists():
        raise FileFormatError(
            f"{folder}: {what} is incomplete (its writer was interrupted; {INCOMPLETE_MARKER} is "
            "still there); write it again, e.g. with --overwrite"
        )
