import numpy as np
import pytest
import torch
from ultralytics.engine.results import Results

from pickpoint.rgbd import CameraRig, Intrinsics

NAMES = {0: "pickable", 1: "non-pickable"}


@pytest.fixture(scope="session")
def untrained():
    """A randomly initialised 4-channel StarBL-YOLO (packaged config, no weights)."""
    from pickpoint.models import PickpointYOLO

    torch.manual_seed(0)
    model = PickpointYOLO("starbl-yolo")
    model.model.names = dict(NAMES)  # training sets names from data.yaml; set them by hand
    return model


@pytest.fixture
def rig():
    return CameraRig.from_intrinsics(Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480))


def fake_results(rows, kpts, shape=(480, 640)):
    """Ultralytics ``Results`` with boxes rows ``x0 y0 x1 y1 conf cls`` and (N, 1, 3) keypoints."""
    boxes = torch.tensor(rows, dtype=torch.float32).reshape(-1, 6)
    kp = torch.tensor(kpts, dtype=torch.float32).reshape(-1, 1, 3)
    img = np.zeros((*shape, 3), np.uint8)
    return Results(img, path="fake.png", names=NAMES, boxes=boxes, keypoints=kp)
