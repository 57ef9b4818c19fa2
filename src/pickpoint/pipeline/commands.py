"""``pickpoint detect``: run harvest perception over files, folders, recordings or a camera;
``pickpoint bag-info``: the topics of a recording.

The loop itself is :func:`pickpoint.pipeline.detect_run.run_detect` (re-exported here). Writes
``<frame>.json``, ``overlays/<frame>.png`` and one line per frame in ``results.jsonl``
(flushed per frame, so the file only ever holds complete lines), and the frames' ``counts``
summed in ``yield.json`` (:mod:`pickpoint.pipeline.tally`). A frame that fails is named on
stderr, skipped and counted; the summary is always printed; the exit code is 1 when any frame
failed. Ctrl-C lets the frame in progress finish, prints the summary and exits 130 (docs/trust.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pickpoint.models.checkpoints import add_trust_argument, with_trust
from pickpoint.pipeline.backends import add_backend_argument
from pickpoint.pipeline.detect_run import DetectInterrupted, load_hand_eye, run_detect
from pickpoint.pipeline.tally import tally_counts

if TYPE_CHECKING:  # numpy is imported by the handlers (``pickpoint --help`` stays fast)
    pass

__all__ = ["DetectInterrupted", "register", "run_detect", "load_hand_eye", "print_summary"]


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
    if line := tally_counts(results).line():  # summed frame counts, e.g. seed 001 yield
        print(line, file=stream)
    print(f"{len(results)} frames, {n_targets} targets, {len(failures)} failed{stopped}; "
          f"results in {out}", file=stream)  # fmt: skip


def detect_config(args: argparse.Namespace) -> Any:
    """The ``PerceptionConfig`` of the detect options: ``--config`` YAML, then ``--imgsz``,
    ``--conf``, ``--method``, ``--backend``, ``--method-option`` (shared by every ``--engine``)."""
    from pickpoint.pipeline.config import PerceptionConfig, parse_method_options

    cfg = PerceptionConfig.load(args.config) if args.config else PerceptionConfig()
    given = (("imgsz", args.imgsz), ("conf", args.conf), ("method", args.method),
             ("backend", getattr(args, "backend", None)))  # fmt: skip
    overrides = {k: v for k, v in given if v is not None}
    if args.method_option:
        overrides["method_options"] = {**(cfg.method_options or {}),
                                       **parse_method_options(args.method_option)}  # fmt: skip
    if overrides:
        cfg = PerceptionConfig.from_dict({**cfg.to_dict(), **overrides})
    return cfg


def _cmd_detect(args: argparse.Namespace) -> int:
    from pickpoint.scale.commands import ray_options_given, run_from_args  # argparse only

    if args.engine == "ray":  # archive-scale: a Ray Data actor pool (docs/scale.md)
        return run_from_args(args)
    ray_only = ray_options_given(args)
    if ray_only:
        from pickpoint.errors import ConfigError

        raise ConfigError(f"{', '.join(ray_only)}: only with --engine ray (docs/scale.md)")
    cfg = detect_config(args)
    from pickpoint.pipeline.sinks import detect_sinks
    from pickpoint.rgbd.sources import open_source
    from pickpoint.rgbd.transforms import load_hand_eye as _load_hand_eye

    interrupted: DetectInterrupted | None = None
    try:
        src = open_source(args.source, args.depth, args.color_topic, args.depth_topic,
                          args.info_topic, args.base_frame, args.camera_frame,
                          args.tolerance_ms, rig=args.rig)  # fmt: skip
        T = _load_hand_eye(args.hand_eye) if args.hand_eye else src.T_base_camera
        with detect_sinks(src, T, args.write_bag, args.view, args.camera_frame,
                          args.base_frame) as on_frame:  # fmt: skip
            results, failures = run_detect(
                src, args.out, None, None, T, args.model, cfg, quiet=args.quiet,
                max_frames=args.max_frames, on_frame=on_frame, prefetch=args.prefetch,
                batch_size=args.batch_size or 1,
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


def _cmd_bag_info(args: argparse.Namespace) -> int:
    if args.json:
        from pickpoint.rgbd.sources.rosbag import bag_info

        print(json.dumps(bag_info(args.path), indent=2))
    else:
        from pickpoint.rgbd.sources.rosbag import format_bag_info

        print(format_bag_info(args.path))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "detect",
        help="harvest perception on images, folders, ROS bags, MCAP, RealSense: JSON, overlays",
        description=(
            "SOURCE: a colour image with --depth, a folder of <stem>_color/<stem>_depth pairs "
            "(or color/ and depth/ sub-folders, or a `pickpoint synth` dataset), 4-channel "
            "RGBA PNGs, a ROS 1 .bag, a ROS 2 bag folder, an .mcap file, or realsense[:SERIAL] "
            "(needs pyrealsense2). Recordings: colour and depth topics are picked when there is "
            "one of each (`pickpoint bag-info` lists them), paired by header stamp, the rig "
            "comes from CameraInfo and, with --base-frame, the hand-eye from /tf "
            "(docs/robot-io.md). A frame that fails is reported, skipped and counted (exit 1 if "
            "any failed); Ctrl-C finishes the current frame, prints the summary and exits 130."
        ),
    )
    p.add_argument("source")
    p.add_argument("--depth", help="depth file for a single colour image (16-bit PNG/TIFF, .npy)")
    p.add_argument("--rig", help="camera rig YAML/JSON (intrinsics; needed for 3D); replaces "
                   "rig.yaml beside the frames or a recording's CameraInfo")  # fmt: skip
    p.add_argument("--hand-eye", help="YAML/JSON with the 4x4 T_base_camera (metres); "
                   "replaces a recording's /tf")  # fmt: skip
    p.add_argument("--model", default="default", help="'default', a packaged name or a .pt path")
    p.add_argument("--config", help="PerceptionConfig YAML")
    p.add_argument("--imgsz", type=int, help="network input size (default: the config's)")
    p.add_argument("--conf", type=float, help="confidence threshold")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--method", help="post-processing method (default: the one the model names; "
                   "a registered name or module:Class, docs/decisions.md 'Methods')")  # fmt: skip
    p.add_argument("--method-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of the method, repeatable (ctd: nms=cwd, classness=replace, "
                   "input_mode=patch ...; docs/seed002.md)")  # fmt: skip
    g = p.add_argument_group("recordings (ROS 1/2 bags, MCAP) and cameras")
    g.add_argument("--color-topic", help="colour image topic (Image or CompressedImage)")
    g.add_argument("--depth-topic", help="depth image topic (16UC1, 32FC1, compressedDepth)")
    g.add_argument("--info-topic", help="CameraInfo of the colour camera (default: the "
                   "camera_info beside the colour topic)")  # fmt: skip
    g.add_argument("--base-frame", help="tf frame of the robot base: T_base_camera from /tf")
    g.add_argument("--camera-frame", help="tf frame of the camera (default: the colour "
                   "images' frame_id)")  # fmt: skip
    g.add_argument("--tolerance-ms", type=float, default=20.0,
                   help="colour/depth pairing tolerance on header stamps (default 20)")  # fmt: skip
    g.add_argument("--max-frames", type=int, help="stop after this many frames")
    add_backend_argument(p)
    p.add_argument("--prefetch", type=int, default=4, metavar="N",
                   help="frames decoded ahead and written behind while the network runs "
                   "(default 4; 0: one thread, strictly one frame after another)")  # fmt: skip
    g.add_argument("--write-bag", metavar="OUT.mcap", help="also write frames + results as a "
                   "ROS 2 recording (.mcap file; other paths: a rosbag2 folder); "
                   "docs/ros2-messages.md")  # fmt: skip
    g.add_argument("--view", metavar="OUT.rrd", help="also log frames, point cloud, boxes and "
                   "3D points for the Rerun viewer (pip install rerun-sdk)")  # fmt: skip
    from pickpoint.scale.commands import add_engine_arguments  # argparse only, no Ray import

    add_engine_arguments(p)
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd_detect))

    b = subparsers.add_parser(
        "bag-info",
        help="list the topics of a ROS 1/2 bag or MCAP file: types, counts, rates, encodings",
        description=(
            "PATH: a ROS 1 .bag, a ROS 2 bag folder or an .mcap/.db3 file. Lists every topic "
            "with its message type, count, rate (from the first 100 messages) and, for images, "
            "the first message's encoding, size and role (colour/depth), and suggests a "
            "`pickpoint detect` line."
        ),
    )
    b.add_argument("path")
    b.add_argument("--json", action="store_true", help="print the rows as JSON")
    b.set_defaults(func=_cmd_bag_info)
