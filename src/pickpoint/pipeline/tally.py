"""Per-session tally of the frames' ``counts``: the yield summary of ``pickpoint detect``.

Seed 001 §3.5 counts the immature tomatoes "to provide data support for yield estimation";
its method reports ``counts = {"immature": n3, "pickable": n2}`` per frame
(:mod:`pickpoint.pipeline.methods.tmppd`). ``pickpoint detect`` sums the ``counts`` of every
finished frame, whatever the method counts (``ctd`` counts the ROI patches it ran, ``starbl``
nothing), prints the sums in its summary and writes them to ``yield.json`` in the output folder:

    {"schema": "pickpoint.yield_tally/1", "frames": 12, "frames_counted": 12,
     "counts": {"immature": 31, "pickable": 9}}

``frames`` is the number of finished frames, ``frames_counted`` those that reported any count.
A run whose frames report no counts writes no ``yield.json`` (and removes one left in the
folder by an earlier run, so that the folder never holds another run's tally) and prints no
yield line. The sums are per-frame counts added up, not distinct fruit: a tomato seen in three
overlapping frames counts three times (there is no tracking); the method says what it counts
(``tmppd`` counts the targets inside the working distance, :meth:`~pickpoint.pipeline.methods.
tmppd.TMPPD.final_counts`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError

__all__ = [
    "TALLY_SCHEMA",
    "YIELD_FILE",
    "YieldTally",
    "record_yield",
    "tally_counts",
    "write_tally",
]

#: Name of the tally file in the output folder of ``pickpoint detect``.
YIELD_FILE = "yield.json"
#: Schema identifier of the file; bump the number on an incompatible change.
TALLY_SCHEMA = "pickpoint.yield_tally/1"


@dataclass
class YieldTally:
    """Counts summed over frames. ``frames``: frames tallied; ``frames_counted``: those with
    any count; ``counts``: name -> sum, sorted by name."""

    frames: int = 0
    frames_counted: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.counts)

    def to_dict(self) -> dict[str, Any]:
        """The ``yield.json`` document."""
        return {"schema": TALLY_SCHEMA, "frames": self.frames,
                "frames_counted": self.frames_counted, "counts": dict(self.counts)}  # fmt: skip

    def line(self) -> str:
        """One summary line, e.g. ``yield over 2 frames: immature 5, pickable 3``; "" when
        there is nothing to say."""
        if not self.counts:
            return ""
        items = ", ".join(f"{k} {v}" for k, v in self.counts.items())
        return f"yield over {self.frames_counted} frame(s): {items}"


def tally_counts(results: Iterable[Any]) -> YieldTally:
    """Sum the ``counts`` of :class:`~pickpoint.pipeline.HarvestResult` s.

    Example:
        >>> from pickpoint.pipeline import HarvestResult
        >>> rs = [HarvestResult.empty(counts={"immature": 2, "pickable": 1}),
        ...       HarvestResult.empty(counts={"immature": 3}), HarvestResult.empty()]
        >>> t = tally_counts(rs)
        >>> t.frames, t.frames_counted, t.counts
        (3, 2, {'immature': 5, 'pickable': 1})
    """
    sums: dict[str, int] = {}
    frames = counted = 0
    for r in results:
        frames += 1
        if r.counts:
            counted += 1
        for k, v in r.counts.items():
            sums[k] = sums.get(k, 0) + int(v)
    return YieldTally(frames, counted, dict(sorted(sums.items())))


def write_tally(out: str | Path, tally: YieldTally) -> Path | None:
    """Write ``tally`` as ``out/yield.json`` and return its path; with no counts, remove a
    ``yield.json`` left there and return ``None``.

    Raises:
        FileFormatError: the file cannot be written or removed (naming it).
    """
    path = Path(out) / YIELD_FILE
    try:
        if not tally:
            path.unlink(missing_ok=True)
            return None
        path.write_text(json.dumps(tally.to_dict(), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot write the yield tally ({exc})") from None
    return path


def record_yield(out: str | Path, results: Iterable[Any], warn: Any = None) -> Path | None:
    """:func:`tally_counts` then :func:`write_tally`, for ``pickpoint detect``. With ``warn``
    given, a file that cannot be written goes to ``warn(text)`` and ``None`` is returned
    instead of failing a run whose frames are all done; without, the error is raised."""
    try:
        return write_tally(out, tally_counts(results))
    except FileFormatError as exc:
        if warn is None:
            raise
        warn(f"pickpoint detect: warning: {exc}")
        return None
