"""Sub-commands of the robot room: ``pickpoint calibrate ...`` and ``pickpoint obstacles ...``.

``calibrate`` (seed 002 §2.3, docs/calibration.md, docs/hand-eye.md):

* ``board``       write the printable circle board (PDF or PNG at its physical size) + board.yaml;
* ``render``      synthetic board views with exact truth (a known camera moved like an arm);
* ``intrinsics``  intrinsics + distortion from ~30 board images -> rig.yaml, camera_info.yaml;
* ``hand-eye``    ``T_gripper_camera`` from board images + the robot's poses (five OpenCV methods);
* ``nine-point``  ``T_gripper_camera`` from nine touched/observed points (rigid fit);
* ``compose``     ``T_base_camera = T_base_gripper · T_gripper_camera`` for one arm pose, the file
  ``pickpoint detect --hand-eye`` reads;
* ``simulate``    the whole chain on synthetic data against exact truth (the accuracy report).

``obstacles`` (seed 002 §2.2.1, docs/obstacles.md):

* ``evaluate``    the obstacle monitor on generated aisle frames against exact truth;
* ``scene``       write generated aisle frames (colour + depth + truth) to look at or replay;
* ``watch``       the monitor over recorded frames (folder, ROS bag, RealSense): one decision each.

Registration is cheap; OpenCV and the solvers are imported inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pickpoint.files import check_out_folder


def _board(args: argparse.Namespace):
    from pickpoint.robot.calibration.board import DEFAULT_BOARD, CircleBoard

    return CircleBoard.load(args.board) if getattr(args, "board", None) else DEFAULT_BOARD


def _intrinsics(path: str):
    from pickpoint.rgbd.camera import CameraRig

    return CameraRig.load(path).color


def _write_out_file(path: Path, text: str) -> None:
    """Write ``--out`` as a file (its folder created); an OSError becomes a FileFormatError."""
    from pickpoint.errors import FileFormatError

    if path.is_dir():
        raise FileFormatError(f"--out {path} is a folder; expected a file name, e.g. {path}/T.yaml")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"--out {path}: cannot write it ({exc})") from None


def _print_warnings(warnings) -> None:
    for w in warnings:
        print(f"pickpoint calibrate: warning: {w}", file=sys.stderr)


def _cmd_board(args: argparse.Namespace) -> int:
    from pickpoint.robot.calibration.board import save_printable

    board = _board(args)
    out = Path(args.out)
    save_printable(board, out, dpi=args.dpi)
    yaml_path = out.with_suffix(".yaml")
    board.save(yaml_path)
    w, h = board.size_m
    print(
        f"wrote {out} ({w * 1000:.1f} x {h * 1000:.1f} mm at {args.dpi} dpi; print at 100 %, "
        f"then measure the circle spacing) and {yaml_path}"
    )
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    if args.views is not None and args.views < 1:
        from pickpoint.errors import ConfigError

        raise ConfigError(f"--views must be >= 1, got {args.views}")
    check_out_folder(args.out)
    if args.arm:
        from pickpoint.robot.calibration.arm_views import write_arm_view_set

        n = 15 if args.views is None else args.views
        folder = write_arm_view_set(args.out, n=n, seed=args.seed, board=_board(args),
                                    noise_sigma=args.noise)  # fmt: skip
        print(
            f"wrote {n} synthetic views of an arm motion to {folder}: images/, poses.csv (the "
            "robot's noisy poses), board.yaml, rig.yaml and truth.json (T_gripper_camera)"
        )
        return 0
    from pickpoint.robot.calibration.board_views import write_view_set

    n = 30 if args.views is None else args.views
    folder = write_view_set(args.out, _board(args), n=n, seed=args.seed, noise_sigma=args.noise)
    print(f"wrote {n} synthetic views with their truth to {folder}")
    return 0


def _cmd_intrinsics(args: argparse.Namespace) -> int:
    from pickpoint.robot.calibration.intrinsics import run_intrinsics

    check_out_folder(args.out)
    calib = run_intrinsics(
        args.images,
        _board(args),
        args.out,
        min_views=args.min_views,
        max_view_rms_px=args.max_view_rms,
        camera_name=args.camera_name,
    )
    i = calib.intrinsics
    used = sum(v.used for v in calib.views)
    print(
        f"intrinsics from {used} of {len(calib.views)} views: fx {i.fx:.2f} fy {i.fy:.2f} "
        f"cx {i.cx:.2f} cy {i.cy:.2f} px, RMS reprojection {calib.rms_px:.3f} px; "
        f"wrote rig.yaml, camera_info.yaml and the report to {args.out}"
    )
    for v in calib.views:
        if not v.used:
            print(f"  skipped {v.name}: {v.reason}")
    return 0


def _cmd_hand_eye(args: argparse.Namespace) -> int:
    from pickpoint.robot.calibration.hand_eye_run import run_hand_eye

    methods = _methods(args.method)
    board = _board(args)
    check_out_folder(args.out)
    if args.rig:
        intrinsics = _intrinsics(args.rig)
    else:  # seed 002 §2.3: intrinsics and extrinsics from the same ~30 images
        from pickpoint.robot.calibration.intrinsics import run_intrinsics

        calib = run_intrinsics(args.images, board, Path(args.out) / "intrinsics")
        intrinsics = calib.intrinsics
        print(
            f"intrinsics from the same images: fx {intrinsics.fx:.2f} fy {intrinsics.fy:.2f} "
            f"cx {intrinsics.cx:.2f} cy {intrinsics.cy:.2f} px, RMS {calib.rms_px:.3f} px "
            f"(wrote {Path(args.out) / 'intrinsics' / 'rig.yaml'})"
        )
    run = run_hand_eye(args.images, args.poses, intrinsics, board, args.out, methods)
    for m, r in run.results.items():
        rms = run.reprojection[m].get("rms_px", float("nan"))
        mark = "  <- chosen" if m == run.best else ""
        print(
            f"{m:>10}: board reprojection {rms:.3f} px, T_base_board spread "
            f"{r.rotation_rms_deg:.3f} deg / {r.translation_rms_mm:.2f} mm{mark}"
        )
    for v in run.views:
        if not v.used:
            print(f"  skipped {v.name}: {v.reason}")
    _print_warnings(run.result.warnings)
    print(f"wrote {Path(args.out) / 'hand_eye.yaml'} (T_gripper_camera) and the report")
    return 0


def _methods(text: str) -> list[str]:
    from pickpoint.robot.calibration.hand_eye import HAND_EYE_METHODS

    return list(HAND_EYE_METHODS) if text == "all" else [m.strip() for m in text.split(",")]


def _cmd_nine_point(args: argparse.Namespace) -> int:
    from pickpoint.robot.calibration.nine_point import nine_point_from_file

    out = check_out_folder(args.out)
    intr = _intrinsics(args.rig) if args.rig else None
    result = nine_point_from_file(args.points, intrinsics=intr)
    out.mkdir(parents=True, exist_ok=True)
    result.save(out / "hand_eye.yaml")
    (out / "report.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    _print_warnings(result.warnings)
    print(
        f"nine-point fit: residual RMS {result.translation_rms_mm:.2f} mm over "
        f"{len(result.per_point)} points; wrote {out / 'hand_eye.yaml'} (T_gripper_camera)"
    )
    return 0


def _cmd_compose(args: argparse.Namespace) -> int:
    import yaml

    from pickpoint.files import read_structured_file
    from pickpoint.robot.calibration.hand_eye_run import compose_base_camera
    from pickpoint.robot.calibration.poses import read_poses

    data = read_structured_file(args.hand_eye, "hand-eye result")
    if not isinstance(data, dict) or "T_gripper_camera" not in data:
        from pickpoint.errors import CalibrationError

        raise CalibrationError(
            f"{args.hand_eye}: expected a mapping with 'T_gripper_camera' (the output of "
            "pickpoint calibrate hand-eye or nine-point)"
        )
    poses = read_poses(args.poses)
    if args.pose not in poses:
        from pickpoint.errors import CalibrationError

        names = ", ".join(list(poses)[:10])
        raise CalibrationError(f"{args.poses}: no pose named {args.pose!r} (found {names})")
    T = compose_base_camera(
        poses[args.pose], data["T_gripper_camera"], f"{args.hand_eye}: T_gripper_camera"
    )
    out = Path(args.out)
    _write_out_file(
        out,
        yaml.safe_dump(
            {
                "T_base_camera": T.tolist(),
                "arm_pose": args.pose,
                "from": {"hand_eye": str(args.hand_eye), "poses": str(args.poses)},
            },
            sort_keys=False,
        ),
    )
    print(f"wrote {out} (T_base_camera at arm pose {args.pose!r}; pickpoint detect --hand-eye)")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from pickpoint.robot.calibration.simulate import run_simulation

    check_out_folder(args.out)
    report = run_simulation(
        args.out, seeds=args.seeds, views=args.views, pairs=args.pairs, quiet=args.quiet
    )
    print(report.summary())
    return 0


def _cmd_obstacles_evaluate(args: argparse.Namespace) -> int:
    from pickpoint.robot.obstacles.runs import run_obstacle_evaluation

    check_out_folder(args.out)
    report = run_obstacle_evaluation(args.out, args.frames, args.seed, args.config)
    print(report.to_markdown())
    print(f"wrote table.md and records.json to {args.out}")
    return 0


def _cmd_obstacles_scene(args: argparse.Namespace) -> int:
    from pickpoint.robot.obstacles.runs import write_aisle_frames

    check_out_folder(args.out)
    folder = write_aisle_frames(args.out, args.frames, args.seed, sequence=args.sequence)
    print(f"wrote {args.frames} aisle frames (colour, depth, truth, rig.yaml) to {folder}")
    return 0


def _cmd_obstacles_watch(args: argparse.Namespace) -> int:
    from pickpoint.robot.obstacles.runs import watch

    if args.out:
        check_out_folder(args.out)
    records = watch(args.source, args.out, rig=args.rig, config_path=args.config,
                    max_frames=args.max_frames)  # fmt: skip
    for r in records:
        print(f"{r['frame']}: {r['command'].upper():<4} {r['reason']}")
    if args.out:
        print(f"wrote {len(records)} decisions to {Path(args.out) / 'decisions.jsonl'}")
    return 0


def _board_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--board",
        help="board.yaml (written by `pickpoint calibrate board`); default: the shipped "
        "4x11 asymmetric circle grid (docs/calibration.md)",
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    cal = subparsers.add_parser(
        "calibrate",
        help="calibrate the eye-in-hand camera: board, intrinsics, hand-eye (seed 002 §2.3)",
        description="Eye-in-hand calibration with a circle board (seed 002 §2.3; "
        "docs/calibration.md, docs/hand-eye.md).",
    )
    sub = cal.add_subparsers(dest="calibrate_command", metavar="STEP", required=True)

    p = sub.add_parser("board", help="write the printable circle board and its board.yaml")
    _board_arg(p)
    p.add_argument("--out", required=True, help="board.pdf or board.png")
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default 300)")
    p.set_defaults(func=_cmd_board)

    p = sub.add_parser("render", help="synthetic board views with exact truth (test data)")
    _board_arg(p)
    p.add_argument("--out", required=True, help="folder for images/, board.yaml, truth.json")
    p.add_argument("--views", type=int, help="number of views (default 30, or 15 with --arm)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise", type=float, default=2.0, help="image noise sigma, grey levels")
    p.add_argument(
        "--arm",
        action="store_true",
        help="views along an arm motion, with the robot's poses.csv (for hand-eye)",
    )
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("intrinsics", help="intrinsics and distortion from ~30 board images")
    _board_arg(p)
    p.add_argument("--images", required=True, help="folder of board images")
    p.add_argument("--out", required=True, help="run folder for rig.yaml, camera_info.yaml, report")
    p.add_argument("--min-views", type=int, default=10, help="fewest usable views (default 10)")
    p.add_argument(
        "--max-view-rms",
        type=float,
        default=1.0,
        help="reject views whose reprojection RMS exceeds this, px (default 1.0)",
    )
    p.add_argument("--camera-name", default="pickpoint", help="name in camera_info.yaml")
    p.set_defaults(func=_cmd_intrinsics)

    p = sub.add_parser("hand-eye", help="T_gripper_camera from board images + robot poses")
    _board_arg(p)
    p.add_argument("--images", required=True, help="folder of board images (stems = pose names)")
    p.add_argument("--poses", required=True, help="robot poses CSV/JSON/YAML (docs/hand-eye.md)")
    p.add_argument(
        "--rig",
        help="rig.yaml from `pickpoint calibrate intrinsics`; without it the "
        "intrinsics are calibrated from the same images first (seed 002 §2.3)",
    )
    p.add_argument("--out", required=True, help="run folder for hand_eye.yaml and the report")
    p.add_argument(
        "--method",
        default="all",
        help="tsai, park, horaud, andreff, daniilidis, a comma list, or all (default)",
    )
    p.set_defaults(func=_cmd_hand_eye)

    p = sub.add_parser("nine-point", help="T_gripper_camera from nine touched/observed points")
    p.add_argument("--points", required=True, help="points file (docs/hand-eye.md)")
    p.add_argument("--rig", help="rig.yaml, needed when points are given as pixel + depth")
    p.add_argument("--out", required=True, help="run folder for hand_eye.yaml and the report")
    p.set_defaults(func=_cmd_nine_point)

    p = sub.add_parser("compose", help="T_base_camera for one arm pose (for detect --hand-eye)")
    p.add_argument("--hand-eye", required=True, help="hand_eye.yaml with T_gripper_camera")
    p.add_argument("--poses", required=True, help="robot poses file holding the arm pose")
    p.add_argument("--pose", required=True, help="name of the arm pose in --poses")
    p.add_argument("--out", required=True, help="YAML to write with T_base_camera")
    p.set_defaults(func=_cmd_compose)

    p = sub.add_parser("simulate", help="the calibration chain on synthetic data vs exact truth")
    p.add_argument("--out", required=True, help="folder for table.md, records.json")
    p.add_argument("--seeds", type=int, default=10, help="independent repetitions (default 10)")
    p.add_argument("--views", type=int, default=30, help="intrinsics views (default 30)")
    p.add_argument("--pairs", type=int, default=15, help="hand-eye pose pairs (default 15)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_simulate)

    obs = subparsers.add_parser(
        "obstacles",
        help="forward obstacle zones of the AGV: evaluate on generated aisles (seed 002 §2.2.1)",
        description="Obstacle zones red < 1 m / yellow 1-2 m / green > 2 m for objects over "
        "2 cm (seed 002 §2.2.1; docs/obstacles.md).",
    )
    osub = obs.add_subparsers(dest="obstacles_command", metavar="STEP", required=True)
    p = osub.add_parser("evaluate", help="the monitor on generated aisle frames vs exact truth")
    p.add_argument("--out", required=True, help="folder for table.md and records.json")
    p.add_argument("--frames", type=int, default=200, help="generated frames (default 200)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--config", help="obstacles YAML (docs/obstacles.md); default: seed values")
    p.set_defaults(func=_cmd_obstacles_evaluate)
    p = osub.add_parser("scene", help="write generated aisle frames with their truth")
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--sequence",
        action="store_true",
        help="one aisle driven through at 0.5 m/s, 10 frames/s (objects come closer)",
    )
    p.set_defaults(func=_cmd_obstacles_scene)
    p = osub.add_parser("watch", help="the monitor on recorded frames: stop / slow / go per frame")
    p.add_argument("source", help="frames folder, ROS bag / MCAP, or realsense[:serial]")
    p.add_argument("--rig", help="rig of the forward sensor (default: the source's own)")
    p.add_argument("--config", help="obstacles YAML: mount, zones, thresholds (docs/obstacles.md)")
    p.add_argument("--out", help="folder for decisions.jsonl")
    p.add_argument("--max-frames", type=int, help="stop after this many frames")
    p.set_defaults(func=_cmd_obstacles_watch)
