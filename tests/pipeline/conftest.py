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


@pytest.fixture(scope="session")
def untrained_ckpt(tmp_path_factory, untrained):
    """The untrained model saved as a checkpoint, for CLI runs (``--model PATH``)."""
    path = tmp_path_factory.mktemp("ckpt") / "untrained.pt"
    untrained.save(path)
    return path


@pytest.fixture(scope="session")
def toy_rgbd():
    """(colour RGB, depth mm, intrinsics) of the 320x240 analytic toy scene."""
    from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene

    intr = Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    return color, depth, intr


def write_pairs(folder, stems, toy, rig=True):
    """Write ``<stem>_color.png`` + ``<stem>_depth.png`` of the toy scene (and rig.yaml)."""
    from pickpoint.rgbd import RGBDFrame

    color, depth, intr = toy
    folder.mkdir(parents=True, exist_ok=True)
    for stem in stems:
        RGBDFrame(color, depth).save(folder / f"{stem}_color.png", folder / f"{stem}_depth.png")
    if rig:
        CameraRig.from_intrinsics(intr).save(folder / "rig.yaml")
    return folder
