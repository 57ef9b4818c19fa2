import subprocess
import sys

import cv2
import numpy as np

import pickpoint
from pickpoint.cli import main
from pickpoint.rgbd import read_depth, read_rgbd_png


def test_version_and_help(capsys):
    try:
        main(["--version"])
    except SystemExit as exc:
        assert exc.code == 0
    assert capsys.readouterr().out.strip() == f"pickpoint {pickpoint.__version__}"
    assert main([]) == 0
    assert "demo" in capsys.readouterr().out


def test_console_script_is_installed():
    out = subprocess.run(
        [sys.executable, "-m", "pickpoint.cli", "--help"], capture_output=True, text=True
    )
    assert out.returncode == 0 and "pickpoint" in out.stdout


def test_core_demo_writes_the_documented_images(tmp_path):
    from pickpoint.demo import run_core_demo

    paths = run_core_demo(tmp_path)
    assert set(paths) == {"color", "depth", "rgbd", "normal_angle", "roi_mask", "roi_patches",
                          "ctd_input"}  # fmt: skip
    rgbd = read_rgbd_png(tmp_path / "rgbd.png")
    depth = read_depth(tmp_path / "depth_mm.png")
    assert rgbd.shape == (480, 640, 4) and depth.dtype == np.uint16
    assert 480 <= depth[depth > 0].min() and depth.max() <= 1000
    mask = cv2.imread(str(tmp_path / "roi_mask.png"), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(mask)) == {0, 255} and (mask > 0).sum() > 1000
    angle = cv2.imread(str(tmp_path / "normal_angle.png"), cv2.IMREAD_UNCHANGED)
    assert angle.dtype == np.uint8 and 1 <= angle[240, 320] <= 9  # sphere front: < 3 deg
    assert abs((int(angle[440, 60]) - 1) * 90 / 254 - 20.0) < 1.5  # the plane is tilted 20 deg
