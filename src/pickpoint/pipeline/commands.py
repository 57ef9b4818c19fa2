"""``pickpoint detect``: run harvest perception over files or folders (issue 6 §3)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

__all__ = ["register", "run_detect", "load_hand_eye"]


def load_hand_eye(path: str | Path):
    """Read ``T_base_camera`` (4x4, metres) from YAML/JSON: a bare 4x4 list or a mapping with
    key ``T_base_camera``."""
    import numpy as np

    from pickpoint.errors import CalibrationError
    from pickpoint.files import read_yaml

    data = read_yaml(path, "hand-eye file")
    if isinstance(data, dict):
        data = data.get("T_base_camera")
    T = np.asarray(data, dtype=np.float64) if data is not None else np.zeros(0)
    if T.shape != (4, 4) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise CalibrationError(f"{path}: T_base_camera must be a 4x4 homogeneous transform")
    return T


def _load_frame(spec, rig):
    from pickpoint.rgbd import RGBDFrame, read_rgbd_png

    if spec.depth is not None:
        return RGBDFrame.load(spec.color, spec.depth, rig, spec.frame_id)
    try:
        return read_rgbd_png(spec.color)
    except Exception:
        from pickpoint.rgbd import read_color

        return read_color(spec.color)  # RGB models only; the perception call says so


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

    Returns ``(results, failures)`` with failures as ``(path, message)``; failing frames are
    reported and skipped, the rest processed.
    """
    import cv2
    import numpy as np

    from pickpoint.data.writer import Progress
    from pickpoint.errors import PickpointError
    from pickpoint.pipeline.overlay import draw_result
    from pickpoint.pipeline.perception import DepthRequiredError, HarvestPerception
    from pickpoint.pipeline.sources import discover
    from pickpoint.rgbd import CameraRig

    specs, found_rig = discover(source, depth)
    rig_obj = CameraRig.load(rig or found_rig) if (rig or found_rig) else None
    T = load_hand_eye(hand_eye) if hand_eye else None
    perceive = HarvestPerception(model, rig_obj, T, config)
    out = Path(out)
    (out / "overlays").mkdir(parents=True, exist_ok=True)
    results, failures = [], []
    bar = Progress(len(specs), "detect", enabled=len(specs) > 1 and not quiet)
    with open(out / "results.jsonl", "w") as jsonl:
        for spec in specs:
            try:
                frame = _load_frame(spec, rig_obj)
                res = perceive(frame, frame_id=spec.frame_id)
            except DepthRequiredError:
                raise
            except (PickpointError, OSError, ValueError) as exc:
                failures.append((str(spec.color), str(exc)))
                print(f"pickpoint detect: skipped {spec.color}: {exc}", file=sys.stderr)
                bar.update()
                continue
            res.to_json(out / f"{spec.frame_id}.json")
            jsonl.write(json.dumps(res.to_dict()) + "\n")
            if overlays:
                rgb = frame.color if hasattr(frame, "color") else np.asarray(frame)[..., :3]
                vis = draw_result(np.ascontiguousarray(rgb), res)
                cv2.imwrite(str(out / "overlays" / f"{spec.frame_id}.png"), vis[..., ::-1])
            results.append(res)
            bar.update()
    return results, failures


def print_summary(results, failures, out: Path, stream=None) -> None:
    """Print one line per frame and a total line."""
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
        ms = sum(r.timings_ms.values())
        print(f"{r.frame_id[:28]:28s} {len(r):7d} {int(r.pickable.sum()):8d} "
              f"{r.dropped_out_of_range:7d} {first:>22s} {ms:6.0f}", file=stream)  # fmt: skip
    n_targets = int(np.sum([len(r) for r in results])) if results else 0
    print(f"{len(results)} frames, {n_targets} targets, {len(failures)} failed; "
          f"results in {out}", file=stream)  # fmt: skip


def _cmd_detect(args: argparse.Namespace) -> int:
    from pickpoint.pipeline.config import PerceptionConfig

    cfg = PerceptionConfig.load(args.config) if args.config else PerceptionConfig()
    overrides = {k: v for k, v in (("imgsz", args.imgsz), ("conf", args.conf)) if v is not None}
    if overrides:
        cfg = PerceptionConfig.from_dict({**cfg.to_dict(), **overrides})
    results, failures = run_detect(
        args.source, args.out, args.depth, args.rig, args.hand_eye, args.model, cfg
    )
    print_summary(results, failures, Path(args.out))
    if failures:
        print(f"pickpoint detect: {len(failures)} frame(s) failed:", file=sys.stderr)
        for path, msg in failures:
            print(f"  {path}: {msg}", file=sys.stderr)
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "detect",
        help="harvest perception on images/folders: JSON, results.jsonl, overlays",
        description=(
            "SOURCE: a colour image with --depth, a folder of <stem>_color/<stem>_depth pairs "
            "(or color/ and depth/ sub-folders, or a `pickpoint synth` dataset), or 4-channel "
            "RGBA PNGs."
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
    p.set_defaults(func=_cmd_detect)
