"""The output folder of :func:`pickpoint.scale.detect_ray`: preparing it and streaming rows into it.

The folder holds ``frames.parquet`` or ``frames.jsonl`` (one row per frame,
:func:`pickpoint.scale.worker.row_schema`) and ``summary.json`` (the returned summary). Rows are
written to ``frames.<ext>.partial`` as batches arrive and renamed when the run is complete, so a
file without the suffix is never a cut-off run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import check_out_folder

__all__ = ["FORMATS", "SUMMARY_FILE", "RowWriter", "prepare_out", "results_file"]

#: output formats and their file names
FORMATS = {"parquet": "frames.parquet", "jsonl": "frames.jsonl"}
SUMMARY_FILE = "summary.json"
_OURS = (*FORMATS.values(), *(f"{n}.partial" for n in FORMATS.values()), SUMMARY_FILE)


def results_file(out: Path, output_format: str) -> Path:
    """``out / frames.<parquet|jsonl>``.

    Raises:
        ConfigError: ``output_format`` not in :data:`FORMATS`.
    """
    if output_format not in FORMATS:
        raise ConfigError(f"--format must be one of {', '.join(FORMATS)}, got {output_format!r}")
    return out / FORMATS[output_format]


def prepare_out(out: str | Path, overwrite: bool = False) -> Path:
    """Make ``out`` ready: refuse a non-empty folder (another run's rows would mix in) unless
    ``overwrite``, which removes only the files a previous run of ours wrote (:data:`FORMATS`,
    their ``.partial`` forms, ``summary.json``); other files are left alone.

    Raises:
        FileFormatError: ``out`` is a file, below a file, not writable
            (:func:`pickpoint.files.check_out_folder`), or not empty without ``overwrite``.
    """
    out = check_out_folder(out)
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise FileFormatError(
                f"--out {out} is not empty; choose a new folder or pass overwrite=True "
                "(--overwrite), which replaces the frames and summary files of an earlier run"
            )
        for name in _OURS:
            (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FileFormatError(f"--out {out}: cannot create the folder ({exc})") from None
    return out


class RowWriter:
    """Append result tables (:func:`~pickpoint.scale.worker.row_schema`) to ``path.partial``;
    :meth:`commit` renames it to ``path``. Use as a context manager."""

    def __init__(self, path: Path, output_format: str) -> None:
        self.path, self.format = path, output_format
        self.partial = path.with_name(path.name + ".partial")
        self._pq: Any = None
        self._fh: Any = None
        self.rows = 0

    def __enter__(self) -> RowWriter:
        from pickpoint.scale.worker import row_schema

        try:
            if self.format == "parquet":
                import pyarrow.parquet as pq

                self._pq = pq.ParquetWriter(self.partial, row_schema())
            else:
                self._fh = open(self.partial, "w", encoding="utf-8")
        except OSError as exc:
            raise FileFormatError(f"{self.partial}: cannot write results ({exc})") from None
        return self

    def write(self, table: Any) -> None:
        """Append a ``pyarrow.Table`` of result rows."""
        from pickpoint.scale.worker import row_schema

        table = table.select(list(row_schema().names)).cast(row_schema())
        if self._pq is not None:
            self._pq.write_table(table)
        else:
            for row in table.to_pylist():  # NaN timings become null: strict JSON
                clean = {k: (None if isinstance(v, float) and v != v else v)
                         for k, v in row.items()}  # fmt: skip
                self._fh.write(json.dumps(clean, allow_nan=False) + "\n")
        self.rows += table.num_rows

    def commit(self) -> Path:
        """Close the file and rename it to its final name; returns that path."""
        self.__exit__(None, None, None)
        self.partial.replace(self.path)
        return self.path

    def __exit__(self, *exc: object) -> None:
        if self._pq is not None:
            self._pq.close()
            self._pq = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None
