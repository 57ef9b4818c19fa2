"""``pickpoint detect``: run harvest perception over files or folders.

Writes ``<frame>.json``, ``overlays/<frame>.png`` and one line per frame in ``results.jsonl``
(flushed per frame, so the file only ever holds complete lines). A frame that fails is named on
stderr, skipped and counted; the summary is always printed; the exit code is 1 when any frame
failed. Ctrl-C lets the frame in progress finish, prints the summary and exits 130 (docs/trust.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from pickpoint.models.checkpoints import add_trust_argument, with_trust

__all__ = ["DetectInterrupted", "register", "run_detect", "load_hand_eye", "print_summary"]

log = logging.getLogger(__name__)


class DetectInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped :func:`run_detect`; carries what was done before it.

    ``results`` and ``failures`` are those of the frames finished before the interrupt (their
    JSON, overlay and ``results.jsonl`` line are complete); ``total`` is the number of frames
    the run had.
    """

    def __init__(self, results: list[Any], failures: list[tuple[str, str]], total: int) -> None:
        done = len(results) + len(failures)
        super().__init__(
            f"stopped after {done} of {total} frame(s); results.jsonl holds the {len(results)} "
            "completed one(s)"
        )
        self.results, self.failures, self.total = results, failures, total


def load_hand_eye(path: str | Path):
    """Read and validate ``T_base_camera``; see :func:`pickpoint.rgbd.transforms.load_hand_eye`
    (kept here for callers of the earlier location)."""
    from pickpoint.rgbd.transforms import load_hand_eye as _load_hand_eye

    return _load_hand_eye(path)


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_channels(path: Path) -> int | None:
    """Channels of a PNG from its IHDR colour type (1, 2, 3 or 4), None if not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(26)
    except OSError:
        return None
    if len(head) < 26 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        return None
    return {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(head[25])


def _load_frame(spec, rig):
    """The frame of ``spec``: colour + depth files, a 4-channel RGB-D PNG, or colour only (for
    RGB models; an RGB-D model refuses it with :class:`DepthRequiredError`)."""
    from pickpoint.rgbd import RGBDFrame, read_color, read_rgbd_png

    if spec.depth is not None:
        return RGBDFrame.load(spec.color, spec.depth, rig, spec.frame_id)
    if _png_channels(spec.color) == 4:
        return read_rgbd_png(spec.color)  # refuses an alpha channel that is not a depth code
    return read_color(spec.color)


def _has_depth(frame: Any) -> bool:
    """True for an RGB-D frame: an ``RGBDFrame`` or an (H, W, 4) R, G, B, D image."""
    shape = getattr(frame, "shape", ())
    return hasattr(frame, "depth") or (len(shape) == 3 and shape[2] == 4)


def _failure_message(spec, exc: BaseException) -> str:
    """One line for a skipped frame; the caller prints the frame's path in front of it."""
    from pickpoint.errors import PickpointError
    from pickpoint.pipeline.perception import DepthRequiredError

    msg = " ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    for prefix in (f"{spec.color}: ", f"{spec.color} + {spec.depth}: "):
        if msg.startswith(prefix):  # the path is already in front of the message
            msg = msg[len(prefix) :]
    if isinstance(exc, DepthRequiredError) and spec.depth is None:
        return f"no depth file for this frame; {msg}"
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
    source: str | Path,
    out: str | Path,
    depth: str | Path | None = None,
    rig: str | Path | None = None,
    hand_eye: str | Path | None = None,
    model: str = "default",
    config: Any = None,
    overlays: bool = True,
    quiet: bool = False,
) -> tuple[list[Any], list[tuple[str, str]]]:
    """Detect over ``source``; writes JSON per frame, ``results.jsonl`` and overlays.

    Returns ``(results, failures)`` with failures as ``(path, message)``. A frame that fails
    for any reason (unreadable file, no depth for an RGB-D model, a PNG whose alpha is not a
    depth code, ...) is reported on stderr with its path, skipped and counted; the others are
    processed. ``results.jsonl`` gets one complete line per finished frame, flushed as it
    goes.

    Ctrl-C lets the frame in progress finish (a second Ctrl-C stops at once) and raises
    :class:`DetectInterrupted`, which carries the results and failures so far.

    Raises:
        PickpointError: a source, rig, hand-eye, model or ``out`` that cannot be used (before
            any frame is processed).
    """
    import warnings

    import cv2
    import numpy as np

    from pickpoint.errors import FileFormatError
    from pickpoint.pipeline.overlay import draw_result
    from pickpoint.pipeline.perception import NO_RIG_MESSAGE, HarvestPerception, NoRigWarning
    from pickpoint.pipeline.sources import discover
    from pickpoint.progress import progress, write
    from pickpoint.rgbd import CameraRig
    from pickpoint.rgbd.transforms import load_hand_eye as _load_hand_eye

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"--out {out} exists and is not a folder")
    specs, found_rig = discover(source, depth)
    rig_obj = CameraRig.load(rig or found_rig) if (rig or found_rig) else None
    T = _load_hand_eye(hand_eye) if hand_eye else None
    perceive = HarvestPerception(model, rig_obj, T, config)
    try:
        out.mkdir(parents=True, exist_ok=True)
        if overlays:
            (out / "overlays").mkdir(exist_ok=True)
        jsonl = open(out / "results.jsonl", "w", encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"--out {out}: cannot write results there ({exc})") from None
    results: list[Any] = []
    failures: list[tuple[str, str]] = []
    bar = progress(len(specs), "detect", enabled=len(specs) > 1 and not quiet)
    interrupted = warned_no_rig = False
    with jsonl, bar, _StopAfterFrame() as stop, warnings.catch_warnings():
        warnings.simplefilter("ignore", NoRigWarning)  # said once, as a CLI line
        try:
            for spec in specs:
                if stop.requested:
                    break
                try:
                    frame = _load_frame(spec, rig_obj)
                    if rig_obj is None and not warned_no_rig and _has_depth(frame):
                        warned_no_rig = True  # HarvestPerception's own warning is muted below
                        write(f"pickpoint detect: warning: {NO_RIG_MESSAGE}")
                    res = perceive(frame, frame_id=spec.frame_id)
                    if overlays:
                        rgb = frame.color if hasattr(frame, "color") else frame[..., :3]
                        vis = draw_result(np.ascontiguousarray(rgb), res)
                        path = out / "overlays" / f"{spec.frame_id}.png"
                        if not cv2.imwrite(str(path), vis[..., ::-1]):
                            raise FileFormatError(f"{path}: OpenCV could not write the overlay")
                    res.to_json(out / f"{spec.frame_id}.json")
                    line = json.dumps(res.to_dict(), allow_nan=False)
                except Exception as exc:  # one frame never stops the folder
                    msg = _failure_message(spec, exc)
                    log.debug("frame %s failed", spec.color, exc_info=True)
                    failures.append((str(spec.color), msg))
                    write(f"pickpoint detect: skipped {spec.color}: {msg}")
                    bar.update()
                    continue
                jsonl.write(line + "\n")  # the frame's files are complete; then its line
                jsonl.flush()
                results.append(res)
                bar.update()
        except KeyboardInterrupt:  # a second Ctrl-C, or no handler of ours could be installed
            interrupted = True
        # a Ctrl-C during the last frame, which then finished, leaves a complete run
        interrupted = interrupted or (stop.requested and len(results) + len(failures) < len(specs))
    if interrupted:
        raise DetectInterrupted(results, failures, len(specs))
    return results, failures


def print_summary(results, failures, out: Path, stream=None, total: int | None = None) -> None:
    """Print one line per frame and a total line (``total``: frames the run had, to say
    how far an interrupted run got)."""
    import numpy as np

    stream = stream or sys.stdout
    print(f"{'frame':28s} {'targets':>7s} {'pickable':>8s} {'dropped':>7s} {'first xyz (mm)':>22s} "
          f"{'ms':>6s}", file=stream)  # fmt: skip
    for r in results:
        seq = r.harvest_sequence
        first = ""
        if seq.size:
            x, y, z = r.xyz_camera[seq[0]] * 1000
            first = f"{x:.0f},{y:.0f},{z:.0f}"
        ms = sum(v for v in r.timings_ms.values() if np.isfinite(v))
        print(f"{r.frame_id[:28]:28s} {len(r):7d} {int(r.pickable.sum()):8d} "
              f"{r.dropped_out_of_range:7d} {first:>22s} {ms:6.0f}", file=stream)  # fmt: skip
    n_targets = int(np.sum([len(r) for r in results])) if results else 0
    done = len(results) + len(failures)
    stopped = f"; stopped after {done} of {total} frames" if total and done < total else ""
    print(f"{len(results)} frames, {n_targets} targets, {len(failures)} failed{stopped}; "
          f"results in {out}", file=stream)  # fmt: skip


def _cmd_detect(args: argparse.Namespace) -> int:
    from pickpoint.pipeline.config import PerceptionConfig

    cfg = PerceptionConfig.load(args.config) if args.config else PerceptionConfig()
    given = (("imgsz", args.imgsz), ("conf", args.conf), ("method", args.method))
    overrides = {k: v for k, v in given if v is not None}
    if overrides:
        cfg = PerceptionConfig.from_dict({**cfg.to_dict(), **overrides})
    interrupted: DetectInterrupted | None = None
    try:
        results, failures = run_detect(
            args.source, args.out, args.depth, args.rig, args.hand_eye, args.model, cfg,
            quiet=args.quiet,
        )  # fmt: skip
    except DetectInterrupted as exc:
        interrupted = exc
        results, failures = exc.results, exc.failures
    print_summary(results, failures, Path(args.out), total=interrupted and interrupted.total)
    if failures:
        print(f"pickpoint detect: {len(failures)} frame(s) failed:", file=sys.stderr)
        for path, msg in failures:
            print(f"  {path}: {msg}", file=sys.stderr)
    if interrupted is not None:
        raise interrupted  # the CLI prints it on one line and exits 130
    return 1 if failures else 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "detect",
        help="harvest perception on images/folders: JSON, results.jsonl, overlays",
        description=(
            "SOURCE: a colour image with --depth, a folder of <stem>_color/<stem>_depth pairs "
            "(or color/ and depth/ sub-folders, or a `pickpoint synth` dataset), or 4-channel "
            "RGBA PNGs. A frame that fails is reported, skipped and counted (exit 1 if any "
            "failed); Ctrl-C finishes the current frame, prints the summary and exits 130."
        ),
    )
    p.add_argument("source")
    p.add_argument("--depth", help="depth file for a single colour image (16-bit PNG/TIFF, .npy)")
    p.add_argument("--rig", help="camera rig YAML/JSON (intrinsics; needed for 3D)")
    p.add_argument("--hand-eye", help="YAML/JSON with the 4x4 T_base_camera (metres)")
    p.add_argument("--model", default="default", help="'default', a packaged name or a .pt path")
    p.add_argument("--config", help="PerceptionConfig YAML")
    p.add_argument("--imgsz", type=int, help="network input size (default: the config's)")
    p.add_argument("--conf", type=float, help="confidence threshold")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--method", help="post-processing method (default: the one the model names; "
                   "a registered name or module:Class, docs/decisions.md 'Methods')")  # fmt: skip
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_detect))
