"""``pickpoint detect --engine ray``: the options of :func:`pickpoint.scale.detect_ray` on the CLI.

:func:`add_engine_arguments` adds ``--engine local|ray``, ``--ray-address``, ``--workers``,
``--batch-size``, ``--format parquet|jsonl`` and ``--overwrite`` to the ``detect`` parser of
:mod:`pickpoint.pipeline.commands`; its handler calls :func:`run_from_args` when
``args.engine == "ray"`` and runs as before otherwise (docs/scale.md, "Commands").
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from pickpoint.errors import ConfigError

__all__ = ["ENGINES", "add_engine_arguments", "ray_options_given", "run_from_args"]

ENGINES = ("local", "ray")
#: the options only --engine ray reads: dest -> (flag, default); the parser takes its defaults
#: from here and :func:`ray_options_given` compares against them
RAY_ONLY = {"ray_address": ("--ray-address", None), "workers": ("--workers", 1),
            "output_format": ("--format", "parquet"),
            "overwrite": ("--overwrite", False)}  # fmt: skip
#: detect options of recordings and cameras, which only the local engine reads
_LOCAL_ONLY = ("color_topic", "depth_topic", "info_topic", "base_frame", "camera_frame",
               "write_bag", "view")  # fmt: skip


def add_engine_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the engine options to ``pickpoint detect``'s parser (an argument group).

    ``--engine`` (default ``local``: the frame-by-frame path), ``--ray-address`` (default: a
    local Ray started in-process), ``--workers`` (actors, one model each; default 1),
    ``--batch-size`` (frames per actor call, default 4; the local engine reads it too: frames
    per network call, default 1), ``--format`` (``parquet``, default, or
    ``jsonl``), and ``--overwrite`` unless the parser has it already. All but ``--engine``
    apply to ``--engine ray`` only.
    """
    from pickpoint.scale.output import FORMATS

    g = parser.add_argument_group("archive-scale inference with Ray Data (docs/scale.md)")
    g.add_argument("--engine", choices=ENGINES, default="local",
                   help="local: frame by frame, JSON + overlays per frame (default); ray: a Ray "
                   "Data actor pool over a folder or .parquet manifest, one row per frame in "
                   "frames.parquet/.jsonl")  # fmt: skip
    g.add_argument("--ray-address", help="Ray cluster to run on ('auto', 'ray://HEAD:10001'); "
                   "default: a local Ray started for the run")  # fmt: skip
    g.add_argument("--workers", type=int, default=RAY_ONLY["workers"][1],
                   help="Ray actors, one model each (default 1)")  # fmt: skip
    g.add_argument("--batch-size", type=int, default=None,
                   help="frames per network call: local engine, for methods that batch "
                   "(seed 000; default 1); ray, frames per actor call (default 4)")  # fmt: skip
    g.add_argument("--format", dest="output_format", choices=tuple(FORMATS),
                   default=RAY_ONLY["output_format"][1],
                   help="result rows: frames.parquet (default) or frames.jsonl")  # fmt: skip
    if "--overwrite" not in parser._option_string_actions:
        g.add_argument("--overwrite", action="store_true",
                       help="--engine ray: replace an earlier run's results in --out")  # fmt: skip


def ray_options_given(args: argparse.Namespace) -> list[str]:
    """The flags of :data:`RAY_ONLY` set away from their defaults (the local engine refuses
    them)."""
    return [flag for dest, (flag, default) in RAY_ONLY.items()
            if getattr(args, dest, default) != default]  # fmt: skip


def run_from_args(args: argparse.Namespace, stream: Any = None) -> int:
    """``pickpoint detect --engine ray``: :func:`~pickpoint.scale.detect_ray` on the parsed
    detect options; prints failures on stderr and one total line; returns the exit code (1 when
    any frame failed, else 0).

    Reads these options of the existing detect parser: ``source``, ``--depth`` (a single
    colour image's depth), ``--rig``, ``--hand-eye``, ``--model`` (``weights``; ``--weights``
    where a parser names it so), ``--config``, ``--imgsz``, ``--conf``, ``--method``,
    ``--method-option``, ``--out``, ``--max-frames``, ``--trust-checkpoint``; and those of
    :func:`add_engine_arguments`. The recording and camera options (``--color-topic``,
    ``--base-frame``, ``--write-bag``, ``--view``, ...) are refused: only the local engine
    reads recordings.

    Raises:
        ConfigError: ``--engine`` is not ``ray``, or a local-only option is given.
        PickpointError: whatever :func:`~pickpoint.scale.detect_ray` refuses.
    """
    from pickpoint.pipeline.commands import detect_config
    from pickpoint.scale.run import detect_ray

    if getattr(args, "engine", "ray") != "ray":
        raise ConfigError(f"run_from_args is the --engine ray path, got --engine {args.engine}")
    for name in _LOCAL_ONLY:
        if getattr(args, name, None):
            raise ConfigError(f"--{name.replace('_', '-')} goes with --engine local (recordings "
                              "and cameras); --engine ray reads image files")  # fmt: skip
    depth = getattr(args, "depth", None)
    sources = [(args.source, depth)] if depth else args.source
    weights = getattr(args, "weights", None) or getattr(args, "model", None) or "default"
    summary = detect_ray(
        sources, args.out, weights=weights, config=detect_config(args), rig=args.rig,
        hand_eye=args.hand_eye, workers=args.workers, batch_size=args.batch_size or 4,
        ray_address=args.ray_address, output_format=args.output_format,
        trust_checkpoint=bool(getattr(args, "trust_checkpoint", False)),
        overwrite=bool(getattr(args, "overwrite", False)),
        max_frames=getattr(args, "max_frames", None),
    )  # fmt: skip
    print_ray_summary(summary, stream)
    return 1 if summary["failed"] else 0


def print_ray_summary(summary: dict[str, Any], stream: Any = None) -> None:
    """One total line on ``stream`` (stdout); each failed frame on stderr."""
    stream = stream or sys.stdout
    if summary["failures"]:
        print(f"pickpoint detect: {summary['failed']} frame(s) failed:", file=sys.stderr)
        for _fid, color, msg in summary["failures"]:
            print(f"  {color}: {msg}", file=sys.stderr)
    if summary["counts"]:
        sums = ", ".join(f"{k} {v}" for k, v in summary["counts"].items())
        print(f"counts over {summary['ok']} frames: {sums}", file=stream)
    print(f"{summary['ok']} frames, {summary['targets']} targets ({summary['pickable']} "
          f"pickable), {summary['failed']} failed; {summary['frames_per_s']:.1f} frames/s with "
          f"{summary['workers']} Ray worker(s); results in {summary['results']}",
          file=stream)  # fmt: skip
