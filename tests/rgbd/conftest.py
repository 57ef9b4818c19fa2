import numpy as np
import pytest

from pickpoint.rgbd import CameraRig, Intrinsics, RGBDFrame


@pytest.fixture
def intr() -> Intrinsics:
    return Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)


@pytest.fixture
def small_frame() -> RGBDFrame:
    rng = np.random.default_rng(0)
    color = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    depth = rng.integers(250, 1100, (48, 64)).astype(np.uint16)
    depth[0, :5] = 0
    rig = CameraRig.from_intrinsics(Intrinsics(60.0, 60.0, 31.5, 23.5, 64, 48))
    return RGBDFrame(color, depth, rig, "small")
