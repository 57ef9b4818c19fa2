"""The service with the real shipped model equals an in-process HarvestPerception call."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.pipeline import HarvestPerception, default_weights
from pickpoint.serve import ServeConfig, create_app
from tests.serve.conftest import png_bytes


@pytest.fixture(scope="module")
def synth_frame():
    # a small frame keeps the CPU time low; seed and index chosen so that it has targets
    return SceneGenerator(SynthParams(width=320, height=240), seed=5).frame(0).rgbd_frame()


def test_real_default_model_matches_in_process_call(tmp_path, synth_frame):
    from fastapi.testclient import TestClient

    assert default_weights().is_file()
    direct = HarvestPerception("default", synth_frame.rig)(synth_frame)
    app = create_app(ServeConfig(state_dir=tmp_path))  # the default factory: shipped model
    files = {"color": ("c.png", png_bytes(synth_frame.color), "image/png"),
             "depth": ("d.png", png_bytes(synth_frame.depth), "image/png")}  # fmt: skip
    rig = json.dumps(synth_frame.rig.to_dict())
    with TestClient(app) as client:
        assert client.get("/healthz").json() == {"status": "ok", "model_loaded": True}
        assert client.get("/v1/models").json()["loaded"]["model"] == "starbl-yolo-synth"
        r = client.post("/v1/perceive", files=files, data={"rig": rig})
    assert r.status_code == 200, r.text
    result = r.json()["result"]
    assert len(direct) > 0
    assert len(result["targets"]) == len(direct)
    assert [t["class_name"] for t in result["targets"]] == direct.class_names()
    got = np.array([t["confidence"] for t in result["targets"]])
    np.testing.assert_allclose(got, direct.confidence, atol=1e-6)
    assert sum(r.json()["tally"].values()) == len(direct)
