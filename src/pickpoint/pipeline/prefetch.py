"""Overlap reading and writing with inference: the bounded queues of ``pickpoint detect``.

A folder run spends its time in three places: decoding the colour and depth files, the network,
and drawing + PNG-encoding the overlay and writing the JSON. OpenCV's decoders and encoders and
the network's kernels release the GIL, so on two cores the three can overlap. Two threads do it,
each behind a bounded queue (so memory stays at ``depth`` frames however large the folder):

- :class:`Prefetcher` reads items from the source and loads them, ``depth`` frames ahead;
- :class:`OrderedWriter` runs the per-frame write-out in submission order.

The main thread keeps the network (one model, one caller). Everything a sequential run does
happens in the same order - the same JSON, the same ``results.jsonl`` lines, the same failures
- and ``depth=0`` runs both inline, with no thread at all (``pickpoint detect --prefetch 0``).
Measured in ``docs/benchmarks.md`` ("detect over a folder").
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["OrderedWriter", "Prefetcher"]

_END = object()
_POLL_S = 0.05  # how often a blocked producer looks at the stop flag


def _put(q: queue.Queue, value: Any, stop: threading.Event) -> bool:
    """Put unless stopped (a consumer that left must not leave the producer blocked)."""
    while not stop.is_set():
        try:
            q.put(value, timeout=_POLL_S)
            return True
        except queue.Full:
            continue
    return False


class Prefetcher:
    """Items of ``items`` with ``load(item)`` already called, in source order.

    Iterating yields ``("frame", item, loaded)``, ``("error", item, exception)`` when ``load``
    raised, and at most one ``("source_error", exception)`` when the source itself raised a
    ``source_errors`` exception (nothing follows it); any other exception of the source is
    re-raised in the iterating thread. At most ``limit`` items are read (``None``: all).

    Args:
        items: an iterator of source items (e.g. ``pickpoint.rgbd.sources`` items).
        load: ``item -> loaded frame``, run in the reader thread when ``depth > 0``.
        depth: frames read ahead (0: read and load inline, no thread).
        limit: most items read.
        source_errors: exception types that end the source with a ``source_error``.
    """

    def __init__(
        self,
        items: Iterator[Any],
        load: Callable[[Any], Any],
        depth: int = 4,
        limit: int | None = None,
        source_errors: tuple[type[BaseException], ...] = (),
    ) -> None:
        if depth < 0:
            raise ValueError(f"prefetch depth must be >= 0, got {depth}")
        self._items, self._load, self._limit = items, load, limit
        self._source_errors = source_errors
        self._depth = depth
        self._stop = threading.Event()
        self._queue: queue.Queue = queue.Queue(maxsize=max(depth, 1))
        self._thread: threading.Thread | None = None
        self.exhausted = False  # True once the end (or the limit, or a source error) was met

    def _next(self, count: int) -> tuple:
        """One step of the source: the tuple to hand out, or ``(_END,)``."""
        if self._limit is not None and count >= self._limit:
            return (_END,)
        try:
            item = next(self._items)
        except StopIteration:
            return (_END,)
        except self._source_errors as exc:
            return ("source_error", exc)
        try:
            return ("frame", item, self._load(item))
        except Exception as exc:  # reported for this item; the source goes on
            return ("error", item, exc)

    def _run(self) -> None:
        count = 0
        while not self._stop.is_set():
            try:
                step = self._next(count)
            except BaseException as exc:  # handed to the consumer, re-raised there
                _put(self._queue, ("raise", exc), self._stop)
                return
            if not _put(self._queue, step, self._stop) or step[0] in (_END, "source_error"):
                return
            count += 1

    def __iter__(self) -> Iterator[tuple]:
        if self._depth:
            self._thread = threading.Thread(target=self._run, name="detect-prefetch", daemon=True)
            self._thread.start()
        count = 0
        while True:
            if self._thread is None:  # inline
                step = self._next(count)
                count += 1
            else:
                step = self._queue.get()
            if step[0] is _END:
                self.exhausted = True
                return
            if step[0] == "raise":
                raise step[1]
            if step[0] == "source_error":
                self.exhausted = True
                yield step
                return
            yield step

    def close(self) -> None:
        """Stop the reader (it finishes the item it is loading) and wait for it."""
        self._stop.set()
        if self._thread is not None:
            while self._thread.is_alive():
                try:  # unblock a reader waiting on a full queue
                    self._queue.get(timeout=_POLL_S)
                except queue.Empty:
                    pass
            self._thread.join()


class OrderedWriter:
    """Runs submitted callables one by one, in submission order, ``depth`` behind the caller.

    ``depth=0`` runs each at once in the caller's thread. A callable that raises stops the
    writer: the exception is re-raised by the next :meth:`submit` or by :meth:`close` (the
    write-out functions of ``pickpoint detect`` catch a frame's own failures themselves).
    """

    def __init__(self, depth: int = 4) -> None:
        if depth < 0:
            raise ValueError(f"writer depth must be >= 0, got {depth}")
        self._depth = depth
        self._queue: queue.Queue = queue.Queue(maxsize=max(depth, 1))
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        if depth:
            self._thread = threading.Thread(target=self._run, name="detect-writer", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while True:
            task = self._queue.get()
            if task is _END:
                return
            if self._error is not None:
                continue  # drain after a failure; the caller is told
            try:
                task()
            except BaseException as exc:
                self._error = exc

    def _raise_pending(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def submit(self, task: Callable[[], Any]) -> None:
        if self._thread is None:
            task()
            return
        self._raise_pending()
        self._queue.put(task)

    def close(self) -> None:
        """Finish every submitted task, stop the thread, re-raise a task's exception."""
        if self._thread is not None:
            self._queue.put(_END)
            self._thread.join()
            self._thread = None
        self._raise_pending()
