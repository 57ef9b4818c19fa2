"""Normal-angle image vs Open3D and kornia normal estimation.

Same organised cloud for all three: a ray-cast tilted plane with spheres at 1280x720 and
2048x1536. Timed: pickpoint's full ``normal_angle_image`` (integral-image normals + 8-bit angle);
Open3D's ``estimate_normals`` (KNN, k = 30, on the valid points, cloud construction excluded);
kornia's ``depth_to_normals`` (Sobel gradients of the back-projected depth, torch CPU).
Target: >= 5x faster than Open3D and no slower than kornia.
"""

from __future__ import annotations

import numpy as np

from benchmarks._report import machine, timeit, write_section
from pickpoint.rgbd import Intrinsics, normal_angle_image, point_cloud
from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene

SIZES = [(1280, 720), (2048, 1536)]


def _scene(w: int, h: int) -> tuple[np.ndarray, Intrinsics]:
    f = 0.9 * w
    intr = Intrinsics(f, f, (w - 1) / 2, (h - 1) / 2, w, h)
    _, depth, _ = render_toy_scene(ToyScene(), intr)
    return depth, intr


def main() -> None:
    rows = []
    try:
        import open3d as o3d
    except ImportError:  # pragma: no cover - bench extra missing
        o3d = None
    try:
        import kornia
        import torch
    except ImportError:  # pragma: no cover
        kornia = None
    for w, h in SIZES:
        depth, intr = _scene(w, h)
        t_pp = timeit(lambda d=depth, k=intr: normal_angle_image(d, k, radius=4), repeat=5)
        t_o3d = t_k = float("nan")
        if o3d is not None:
            pts = point_cloud(depth, intr).reshape(-1, 3)
            pts = pts[np.isfinite(pts[:, 2])].astype(np.float64)
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
            param = o3d.geometry.KDTreeSearchParamKNN(knn=30)
            t_o3d = timeit(lambda p=pcd, q=param: p.estimate_normals(q), repeat=3)
        if kornia is not None:
            d = torch.from_numpy(depth.astype(np.float32) / 1000.0)[None, None]
            K = torch.from_numpy(intr.K.astype(np.float32))[None]
            with torch.inference_mode():
                t_k = timeit(
                    lambda d=d, K=K: kornia.geometry.depth.depth_to_normals(d, K), repeat=5
                )
        rows.append((f"{w}x{h}", t_pp, t_o3d, t_k))
        print(f"{w}x{h}: pickpoint {t_pp * 1e3:.1f} ms, open3d {t_o3d * 1e3:.1f} ms, "
              f"kornia {t_k * 1e3:.1f} ms")  # fmt: skip

    threads = ""
    if kornia is not None:
        threads = f" torch threads: {torch.get_num_threads()}."
    lines = [
        f"Machine: {machine()}.{threads} "
        "Command: `make bench` (or `python -m benchmarks normals`).",
        "",
        "| depth map | pickpoint `normal_angle_image` (ms) | Open3D `estimate_normals` k=30 (ms) "
        "| kornia `depth_to_normals` (ms) | Open3D / pickpoint | kornia / pickpoint |",
        "|---|---|---|---|---|---|",
    ]
    for size, a, b, c in rows:
        ms = f"| {size} | {a * 1e3:.1f} | {b * 1e3:.1f} | {c * 1e3:.1f} "
        lines.append(ms + f"| {b / a:.1f}x | {c / a:.2f}x |")
    lines += [
        "",
        "Targets: Open3D / pickpoint >= 5 and kornia / pickpoint >= 1. pickpoint's time "
        "includes the 8-bit angle encoding; the others stop at normal vectors. Open3D is given "
        "only the valid "
        "points and its cloud construction is not timed. Open3D's wheel needs the system "
        "library libusb-1.0 (Debian: `apt-get install libusb-1.0-0`).",
    ]
    write_section("Normal-angle image (RGB-D core)", "\n".join(lines))


if __name__ == "__main__":
    main()
