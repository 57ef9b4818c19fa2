"""The loop of ``pickpoint detect`` (:func:`run_detect`): frames from a source through
``HarvestPerception`` into ``<frame>.json``, ``overlays/<frame>.png``, ``results.jsonl`` and
``yield.json``, with the decoding ahead and writing behind of :mod:`pickpoint.pipeline.prefetch`.
A frame that fails is named, skipped and counted; Ctrl-C lets the frame in progress finish
(docs/trust.md). The command line around it is :mod:`pickpoint.pipeline.commands`.
"""

from __future__ import annotations

import functools
import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pickpoint.pipeline.tally import record_yield

if TYPE_CHECKING:  # numpy is imported by run_detect (``pickpoint --help`` stays fast)
    import numpy as np

__all__ = ["DetectInterrupted", "load_hand_eye", "run_detect"]

log = logging.getLogger("pickpoint.pipeline.commands")


class DetectInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped :func:`run_detect`; carries what was done before it.

    ``results`` and ``failures`` are those of the frames finished before the interrupt (their
    JSON, overlay and ``results.jsonl`` line are complete); ``total`` is the number of frames
    the run had (None for a live source).
    """

    def __init__(
        self, results: list[Any], failures: list[tuple[str, str]], total: int | None
    ) -> None:
        done = len(results) + len(failures)
        of = f" of {total}" if total is not None else ""
        super().__init__(
            f"stopped after {done}{of} frame(s); results.jsonl holds the {len(results)} "
            "completed one(s)"
        )
        self.results, self.failures, self.total = results, failures, total


def load_hand_eye(path: str | Path):
    """Read and validate ``T_base_camera``; see :func:`pickpoint.rgbd.transforms.load_hand_eye`
    (kept here for callers of the earlier location)."""
    from pickpoint.rgbd.transforms import load_hand_eye as _load_hand_eye

    return _load_hand_eye(path)


def _has_depth(frame: Any) -> bool:
    """True for an RGB-D frame: an ``RGBDFrame`` or an (H, W, 4) R, G, B, D image."""
    shape = getattr(frame, "shape", ())
    return hasattr(frame, "depth") or (len(shape) == 3 and shape[2] == 4)


def _failure_message(item, exc: BaseException) -> str:
    """One line for a skipped frame; the caller prints the frame's origin in front of it."""
    from pickpoint.errors import PickpointError
    from pickpoint.pipeline.perception import DepthRequiredError

    msg = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    origin = str(item.origin)
    if msg.startswith(f"{origin}: "):  # the origin is already in front of the message
        msg = msg[len(origin) + 2 :]
    elif msg.startswith(f"{origin} + ") and ": " in msg[len(origin) :]:  # colour + depth files
        msg = msg[msg.index(": ", len(origin)) + 2 :]
    if isinstance(exc, DepthRequiredError) and item.no_depth_hint:
        return f"{item.no_depth_hint}; {msg}"
    if isinstance(exc, PickpointError):
        return msg
    if isinstance(exc, OSError):
        return f"cannot read or write ({msg})"
    return f"internal error: {type(exc).__name__}: {msg}"


class _StopAfterFrame:
    """Within the ``with``: the first Ctrl-C only sets :attr:`requested`, so that the frame in
    progress finishes and its files stay complete; a second one interrupts at once. Only where
    Python's default SIGINT handler is in place (main thread, nobody else handling it)."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _StopAfterFrame:
        import signal
        import threading

        if (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def run_detect(
    source: Any,
    out: str | Path,
    depth: str | Path | None = None,
    rig: str | Path | None = None,
    hand_eye: str | Path | np.ndarray | None = None,
    model: str = "default",
    config: Any = None,
    overlays: bool = True,
    quiet: bool = False,
    *,
    color_topic: str | None = None,
    depth_topic: str | None = None,
    info_topic: str | None = None,
    base_frame: str | None = None,
    camera_frame: str | None = None,
    tolerance_ms: float = 20.0,
    max_frames: int | None = None,
    on_frame: Any = None,
    prefetch: int = 4,
    batch_size: int = 1,
) -> tuple[list[Any], list[tuple[str, str]]]:
    """Detect over ``source``; writes JSON per frame, ``results.jsonl`` and overlays.

    ``source`` is anything :func:`pickpoint.rgbd.sources.open_source` opens (an image, a
    folder, a ROS 1/2 recording, ``realsense[:serial]``; the topic and frame arguments go to
    it), or an already opened :class:`~pickpoint.rgbd.sources.FrameSource`. The rig is
    ``rig`` when given, else the source's (``rig.yaml`` beside the frames, the recording's
    ``CameraInfo``, the device); the hand-eye ``hand_eye`` (a file, or an already loaded
    4x4, which ``HarvestPerception`` validates) when given, else the source's (a recording's
    ``/tf`` with ``base_frame``).

    Returns ``(results, failures)`` with failures as ``(origin, message)``. A frame that fails
    for any reason (unreadable file or message, no depth for an RGB-D model, a PNG whose alpha
    is not a depth code, ...) is reported on stderr with its origin, skipped and counted; the
    others are processed. A recording that cannot be read to its end gives its frames before
    the damage, then one failure naming the recording. ``results.jsonl`` gets one complete
    line per finished frame, flushed as it goes. ``max_frames`` stops after that many frames;
    ``on_frame(item, frame, result)``, when given, is called for each frame after its JSON and
    overlay are written and before its ``results.jsonl`` line (an exception there fails the
    frame, and the line is not written): the hook for sinks such as a ROS 2 recording. It runs
    in the writer thread when ``prefetch > 0``, one frame at a time, in frame order.
    ``prefetch``: frames read and decoded ahead, and written behind, while the network runs
    (:mod:`pickpoint.pipeline.prefetch`); 0 does everything in this thread. ``batch_size``:
    frames per network call for methods that batch (:meth:`HarvestPerception.perceive_batch`;
    a batch with a bad frame is rerun frame by frame, so the failure is named as before).

    Ctrl-C lets the frame in progress finish (a second Ctrl-C stops at once) and raises
    :class:`DetectInterrupted`, which carries the results and failures so far.

    Raises:
        PickpointError: a source, rig, hand-eye, model or ``out`` that cannot be used (before
            any frame is processed).
    """
    import warnings

    import cv2
    import numpy as np

    from pickpoint.errors import ConfigError, FileFormatError, PickpointError
    from pickpoint.pipeline.overlay import draw_result
    from pickpoint.pipeline.perception import NO_RIG_MESSAGE, HarvestPerception, NoRigWarning
    from pickpoint.pipeline.prefetch import OrderedWriter, Prefetcher
    from pickpoint.progress import progress, write
    from pickpoint.rgbd.sources import open_source
    from pickpoint.rgbd.transforms import load_hand_eye as _load_hand_eye

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"--out {out} exists and is not a folder")
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"--max-frames must be >= 1, got {max_frames}")
    if not (isinstance(prefetch, int) and 0 <= prefetch <= 64):
        raise ConfigError(f"--prefetch must be an integer in [0, 64], got {prefetch!r}")
    if not (isinstance(batch_size, int) and 1 <= batch_size <= 256):
        raise ConfigError(f"--batch-size must be an integer in [1, 256], got {batch_size!r}")
    if isinstance(source, str | Path):
        src = open_source(source, depth, color_topic, depth_topic, info_topic, base_frame,
                          camera_frame, tolerance_ms, rig=rig)  # fmt: skip
    elif rig is not None or depth is not None:
        raise ConfigError(
            "rig/depth go with a source path; an opened source carries its own "
            "(open_source(..., rig=...))"
        )
    else:
        src = source
    rig_obj = src.rig
    if hand_eye is None:
        T = src.T_base_camera
    else:
        T = _load_hand_eye(hand_eye) if isinstance(hand_eye, str | Path) else hand_eye
    perceive = HarvestPerception(model, rig_obj, T, config)
    try:
        total: int | None = len(src)
    except TypeError:  # a live source
        total = None
    if max_frames is not None:
        total = max_frames if total is None else min(total, max_frames)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if overlays:
            (out / "overlays").mkdir(exist_ok=True)
        jsonl = open(out / "results.jsonl", "w", encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"--out {out}: cannot write results there ({exc})") from None
    for note in getattr(src, "notes", ()):
        write(f"pickpoint detect: note: {note}")
    results: list[Any] = []
    failures: list[tuple[str, str]] = []
    bar = progress(total or 0, "detect", enabled=(total or 0) > 1 and not quiet)
    interrupted = warned_no_rig = False

    def fail(item: Any, exc: BaseException) -> None:  # in the writer, in frame order
        msg = _failure_message(item, exc)
        log.debug("frame %s failed", item.origin, exc_info=exc)
        failures.append((item.origin, msg))
        write(f"pickpoint detect: skipped {item.origin}: {msg}")
        bar.update()

    def finish(item: Any, frame: Any, res: Any) -> None:  # in the writer, in frame order
        try:
            if overlays:
                rgb = frame.color if hasattr(frame, "color") else frame[..., :3]
                vis = draw_result(np.ascontiguousarray(rgb), res)
                path = out / "overlays" / f"{item.frame_id}.png"
                if not cv2.imwrite(str(path), vis[..., ::-1]):
                    raise FileFormatError(f"{path}: OpenCV could not write the overlay")
            res.to_json(out / f"{item.frame_id}.json")
            line = json.dumps(res.to_dict(), allow_nan=False)
            if on_frame is not None:
                on_frame(item, frame, res)
        except Exception as exc:  # one frame never stops the folder
            fail(item, exc)
            return
        jsonl.write(line + "\n")  # the frame's files are complete; then its line
        jsonl.flush()
        results.append(res)
        bar.update()

    def source_failed(exc: BaseException) -> None:  # the source cannot go on (damaged recording)
        origin = str(getattr(src, "path", source))
        msg = " ".join(str(exc).split())
        msg = msg[len(origin) + 2 :] if msg.startswith(f"{origin}: ") else msg
        failures.append((origin, msg))
        write(f"pickpoint detect: skipped the rest of {origin}: {msg}")

    # Reading/decoding ahead and writing behind overlap with the network (pipeline/prefetch.py);
    # prefetch=0 runs all three in this thread, in the same order.
    items = iter(src)
    reader = Prefetcher(items, lambda item: item.load(), prefetch, max_frames, (PickpointError,))
    writer = OrderedWriter(prefetch)
    pending: list[tuple[Any, Any]] = []  # frames waiting for a full batch

    def perceive_one(item: Any, frame: Any) -> None:
        try:
            res = perceive(frame, frame_id=item.frame_id)
        except Exception as exc:  # one frame never stops the folder
            writer.submit(functools.partial(fail, item, exc))
            return
        writer.submit(functools.partial(finish, item, frame, res))

    def flush() -> None:  # the pending frames through one network call (batch_size > 1)
        batch = pending[:]
        pending.clear()
        if len(batch) == 1:
            perceive_one(*batch[0])
            return
        try:
            done = perceive.perceive_batch([f for _, f in batch], [i.frame_id for i, _ in batch])
        except Exception:  # a bad frame fails its batch: one by one, to name it
            for item, frame in batch:
                perceive_one(item, frame)
            return
        for (item, frame), res in zip(batch, done, strict=True):
            writer.submit(functools.partial(finish, item, frame, res))

    with jsonl, bar, _StopAfterFrame() as stop, warnings.catch_warnings():
        warnings.simplefilter("ignore", NoRigWarning)  # said once, as a CLI line
        try:
            for kind, *payload in reader:
                if kind == "source_error":
                    if pending:
                        flush()
                    writer.submit(functools.partial(source_failed, payload[0]))
                    break
                if stop.requested:
                    break  # frames read but not started are dropped, as unread ones
                item, frame = payload
                if kind == "error":
                    if pending:
                        flush()  # keep the frame order of the failures
                    writer.submit(functools.partial(fail, item, frame))
                    continue
                if rig_obj is None and not warned_no_rig and _has_depth(frame):
                    warned_no_rig = True  # HarvestPerception's own warning is muted below
                    write(f"pickpoint detect: warning: {NO_RIG_MESSAGE}")
                if batch_size == 1:
                    perceive_one(item, frame)
                    continue
                pending.append((item, frame))
                if len(pending) >= batch_size:
                    flush()
            else:
                if pending:
                    flush()
        except KeyboardInterrupt:  # a second Ctrl-C, or no handler of ours could be installed
            interrupted = True
        finally:
            reader.close()
            writer.close()  # every frame handed to it is written before the summary
            close = getattr(items, "close", None)
            if close is not None:
                close()  # a recording's stream, a camera's pipeline
        # a Ctrl-C during the last frame, which then finished, leaves a complete run
        interrupted = interrupted or (stop.requested and not reader.exhausted)
    record_yield(out, results, write)  # yield.json, also for an interrupted run
    if interrupted:
        raise DetectInterrupted(results, failures, total)
    return results, failures
