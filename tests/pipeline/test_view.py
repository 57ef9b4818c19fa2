"""The optional Rerun viewer output (``rerun-sdk`` is not a dependency)."""

import subprocess
import sys

import numpy as np
import pytest

from pickpoint.errors import PickpointError
from pickpoint.pipeline import view
from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame

from ._result_samples import multi_point_result


def test_without_rerun_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    with pytest.raises(PickpointError, match="pip install rerun-sdk") as info:
        view.RerunLogger(tmp_path / "v.rrd")
    assert isinstance(info.value, ImportError)
    assert not (tmp_path / "v.rrd").exists()


def test_recording_is_written(tmp_path):
    pytest.importorskip("rerun")
    rig = CameraRig.from_intrinsics(Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480))
    rng = np.random.default_rng(0)
    frame = RGBDFrame(
        rng.integers(0, 256, (480, 640, 3), dtype=np.uint8),
        rng.integers(300, 3000, (480, 640), dtype=np.uint16),
        rig,
    )
    path = tmp_path / "v.rrd"
    with view.RerunLogger(path, max_points=2000) as v:
        v.log(frame, multi_point_result(), stamp_ns=1_000_000_000)
        v.log(frame.color, multi_point_result())  # colour only
        v.log(None, multi_point_result())
    assert v.frames_logged == 3
    assert path.is_file() and path.stat().st_size > 0
    with pytest.raises(PickpointError, match="closed"):
        v.log(None, multi_point_result())
    # the CLI in the same package reads it back (skipped where it cannot run)
    out = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "print", str(path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    if out.returncode != 0:
        pytest.skip(f"rerun CLI unavailable: {out.stderr[-200:]}")
    for entity in ("world/camera/color", "world/camera/depth", "world/cloud",
                   "world/camera/boxes", "world/points/cut", "world/points/grasp_3"):  # fmt: skip
        assert entity in out.stdout
