"""``pickpoint demo``: runs the RGB-D core on an embedded synthetic frame.

Until the harvest pipeline lands, the demo shows what exists: it ray-casts a tilted plane and a
few fruit-like spheres (``pickpoint.rgbd.toyscene``), then writes the fused 4-channel image
(seed 000 §2.2.1), the normal-angle image (seed 002 §2.2.3), the ROI mask (seed 002 §2.2.2)
with its merged patches, and the seed 002 4-channel input into ``runs/demo/``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["run_demo", "register"]


def run_demo(out_dir: str | Path = "runs/demo") -> dict[str, Path]:
    """Write the demo images; returns ``{name: path}``."""
    import cv2
    import numpy as np

    from pickpoint.rgbd import (
        CameraRig,
        Intrinsics,
        RGBDFrame,
        ctd_input,
        fuse_rgbd,
        merge_patches,
        normal_angle_image,
        roi_mask,
        roi_patches,
        write_rgbd_png,
    )
    from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    intr = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    frame = RGBDFrame(color, depth, CameraRig.from_intrinsics(intr), frame_id="toy")

    paths = {
        "color": out / "color.png",
        "depth": out / "depth_mm.png",
        "rgbd": out / "rgbd.png",
        "normal_angle": out / "normal_angle.png",
        "roi_mask": out / "roi_mask.png",
        "roi_patches": out / "roi_patches.png",
        "ctd_input": out / "ctd_input.png",
    }
    frame.save(paths["color"], paths["depth"])
    write_rgbd_png(paths["rgbd"], fuse_rgbd(frame))
    cv2.imwrite(str(paths["normal_angle"]), normal_angle_image(depth, intr))
    mask = roi_mask(color, depth)
    cv2.imwrite(str(paths["roi_mask"]), mask.astype(np.uint8) * 255)
    rects = merge_patches(roi_patches(mask, patch=64), (intr.width, intr.height), gap=0, border=16)
    overlay = cv2.cvtColor(color, cv2.COLOR_RGB2BGR)
    for x0, y0, x1, y1 in rects:
        cv2.rectangle(overlay, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), (255, 255, 0), 2)
    cv2.imwrite(str(paths["roi_patches"]), overlay)
    cv2.imwrite(str(paths["ctd_input"]), ctd_input(frame))  # L, a, b, masked normal as 4 bytes
    return paths


def _cmd_demo(args: argparse.Namespace) -> int:
    paths = run_demo(args.out)
    print(f"pickpoint demo: wrote {len(paths)} images to {Path(args.out).resolve()}")
    for name, path in paths.items():
        print(f"  {name:13s} {path}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="run the RGB-D core on an embedded synthetic frame")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.set_defaults(func=_cmd_demo)
