"""One progress bar for every long-running command (``synth``, ``detect``, ...), built on tqdm.

The bar goes to stderr (stdout stays clean for tables and pipes) and is shown only when that
stream is a terminal and the caller has not switched it off (``--quiet``): in a log file or a
CI job a redrawn bar is noise. Messages printed while a bar runs should go through
:func:`write`, which keeps the bar intact.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import IO, Any

__all__ = ["progress", "write"]


def _is_tty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):  # closed or not a real stream
        return False


def progress(
    iterable_or_total: Iterable[Any] | int,
    desc: str = "",
    enabled: bool = True,
    file: IO[str] | None = None,
    unit: str = "frame",
) -> Any:
    """A tqdm bar over an iterable, or of ``total`` steps advanced with ``bar.update()``.

    Args:
        iterable_or_total: what to iterate (``for x in progress(items, "detect")``) or the
            number of steps (``bar = progress(n, "synth"); bar.update(); bar.close()``).
        desc: label in front of the bar.
        enabled: ``False`` (e.g. ``--quiet``) never draws; ``True`` draws only when ``file``
            is a terminal.
        file: stream of the bar, default ``sys.stderr``.
        unit: name of one step in the rate (``frame/s``).

    Returns:
        a ``tqdm.tqdm`` (usable as a context manager; ``close()`` it when done). A disabled bar
        writes nothing (and, as tqdm does, does not count).

    Example:
        >>> import io
        >>> with progress(3, "demo", file=io.StringIO()) as bar:  # not a terminal: silent
        ...     for _ in range(3):
        ...         bar.update()
        >>> bar.disable
        True
    """
    from tqdm import tqdm

    stream = sys.stderr if file is None else file
    disable = not (enabled and _is_tty(stream))
    if isinstance(iterable_or_total, int):
        return tqdm(total=iterable_or_total, desc=desc, file=stream, disable=disable, unit=unit,
                    dynamic_ncols=True, leave=True)  # fmt: skip
    return tqdm(iterable_or_total, desc=desc, file=stream, disable=disable, unit=unit,
                dynamic_ncols=True, leave=True)  # fmt: skip


def write(message: str, file: IO[str] | None = None) -> None:
    """Print one line without breaking a progress bar that is being drawn (``tqdm.write``)."""
    from tqdm import tqdm

    tqdm.write(message, file=sys.stderr if file is None else file)
