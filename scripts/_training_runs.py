"""What the model-card scripts read from an Ultralytics training run folder."""

from __future__ import annotations

import csv
from pathlib import Path


def last_epoch(run: Path) -> dict[str, str]:
    """The last row of ``run/results.csv`` (stripped keys and values); ``{}`` without one."""
    path = Path(run) / "results.csv"
    if not path.is_file():
        return {}
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return {k.strip(): v.strip() for k, v in rows[-1].items()} if rows else {}
