"""Fixtures of the service tests: a fake perception (no model), apps, clients, frames."""

from __future__ import annotations

import io
import threading
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from pickpoint.pipeline import HarvestResult, PerceptionConfig
from pickpoint.serve import ServeConfig, create_app

NAMES = {0: "pickable", 1: "non-pickable"}


def fixed_result(frame_id: str = "") -> HarvestResult:
    """Three targets: two pickable (located), one non-pickable without a 3D point."""
    nan = float("nan")
    return HarvestResult.from_single_point(
        class_id=[0, 0, 1],
        confidence=[0.9, 0.8, 0.7],
        xyxy=[[10, 10, 50, 80], [60, 10, 100, 80], [5, 5, 20, 20]],
        pick_xy=[[30, 12], [80, 12], [nan, nan]],
        pick_confidence=[0.95, 0.9, nan],
        depth_m=[0.5, 0.6, nan],
        xyz_camera=[[0.1, -0.2, 0.5], [0.2, -0.2, 0.6], [nan] * 3],
        xyz_base=[[0.5, 0.1, 1.0], [0.6, 0.1, 1.0], [nan] * 3],
        distance_m=[0.55, 0.65, nan],
        order=[0, 1, -1],
        names=dict(NAMES),
        pickable_ids=(0,),
        frame_id=frame_id,
        model="fake",
        method="starbl",
        image_size=(128, 96),
    )


class FakePerception:
    """Stands in for HarvestPerception: records its calls, returns :func:`fixed_result`;
    with ``gate`` it blocks each call until the event is set."""

    def __init__(self, config: PerceptionConfig, gate: threading.Event | None = None):
        self.config = config
        self.method = SimpleNamespace(name=config.method or "starbl", config=config)
        self.model_name = "fake-model"
        self.point_names = ("cut",)
        self.rig = None
        self.T_base_camera = np.eye(4)
        self.gate = gate
        self.calls: list[dict] = []
        self.started = threading.Event()

    def __call__(self, frame, frame_id=None):
        self.calls.append({"frame": frame, "frame_id": frame_id, "config": self.config,
                           "method_config": self.method.config, "rig": self.rig,
                           "T": self.T_base_camera})  # fmt: skip
        self.started.set()
        if self.gate is not None:
            assert self.gate.wait(20), "test gate never opened"
        return fixed_result(frame_id or "")


class FakeFactory:
    """``perception_factory`` building (and keeping) :class:`FakePerception` s."""

    def __init__(self, gate: threading.Event | None = None):
        self.gate = gate
        self.built: list[FakePerception] = []

    def __call__(self, config: PerceptionConfig) -> FakePerception:
        p = FakePerception(config, self.gate)
        self.built.append(p)
        return p


@pytest.fixture
def make_client(tmp_path):
    """``make_client(**ServeConfig fields, factory=...) -> (TestClient, factory)``, started."""
    opened = []

    def make(factory=None, raise_server_exceptions=True, **fields):
        factory = factory or FakeFactory()
        fields.setdefault("state_dir", tmp_path / "state")
        app = create_app(ServeConfig(**fields), perception_factory=factory)
        client = TestClient(app, raise_server_exceptions=raise_server_exceptions)
        client.__enter__()
        opened.append(client)
        return client, factory

    yield make
    for c in opened:
        c.__exit__(None, None, None)


@pytest.fixture
def client(make_client):
    return make_client()[0]


def png_bytes(image: np.ndarray) -> bytes:
    """PNG of an RGB (H, W, 3) image, a 16-bit (H, W) depth or a BGRA (H, W, 4) image."""
    img = (
        cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 and image.shape[2] == 3 else image
    )
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


@pytest.fixture
def frame_files():
    """A small colour PNG and its 16-bit depth PNG (96 x 128), as upload bytes."""
    rng = np.random.default_rng(0)
    color = rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)
    depth = np.full((96, 128), 600, np.uint16)
    return {"color": color, "depth": depth, "color_png": png_bytes(color),
            "depth_png": png_bytes(depth)}  # fmt: skip
