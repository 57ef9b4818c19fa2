"""Shared helpers for ``make bench``: timing and writing sections of docs/benchmarks.md."""

from __future__ import annotations

import re
import statistics
import time
from collections.abc import Callable
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
HEADER = (
    "# Benchmarks\n\n"
    "Written by `make bench` (`python -m benchmarks`); each section by one script in "
    "`benchmarks/`. Ratios are measured side by side in one run on the machine named in the "
    "section; absolute times only mean something on that machine.\n"
)


def timeit(
    fn: Callable[[], object],
    repeat: int = 7,
    warmup: int = 1,
    reduce: Callable[[list[float]], float] = statistics.median,
) -> float:
    """Wall time of ``fn()`` in seconds over ``repeat`` runs after ``warmup`` runs, reduced by
    ``reduce`` (median by default; ``min`` for best-of-n on a noisy shared machine)."""
    for _ in range(warmup):
        fn()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return reduce(runs)


def machine() -> str:
    """One line naming the machine (``pickpoint.eval.efficiency.machine_description``)."""
    from pickpoint.eval.efficiency import machine_description

    return machine_description()


def write_section(title: str, body: str, doc: Path = DOC) -> None:
    """Replace (or append) the ``## title`` section of docs/benchmarks.md with ``body``."""
    text = doc.read_text() if doc.exists() else HEADER
    block = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _: block + "\n", text, count=1)
    else:
        text = text.rstrip() + "\n\n" + block
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text.rstrip() + "\n")
