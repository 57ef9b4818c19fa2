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


def test_conf_moves_the_shipped_models_calibrated_threshold(tmp_path, synth_frame):
    """The shipped StarBL model applies its second look's stored ``min_score``
    (``conf_source`` ``"model"``); ``conf`` 0.99 overrides it for the targets, ``"model"``
    goes back (docs/serve.md, "Settings")."""
    from fastapi.testclient import TestClient

    app = create_app(ServeConfig(state_dir=tmp_path))
    files = {"color": ("c.png", png_bytes(synth_frame.color), "image/png"),
             "depth": ("d.png", png_bytes(synth_frame.depth), "image/png")}  # fmt: skip
    rig = json.dumps(synth_frame.rig.to_dict())
    with TestClient(app) as client:

        def confidences() -> list[float]:
            r = client.post("/v1/perceive", files=files, data={"rig": rig})
            assert r.status_code == 200, r.text
            return [t["confidence"] for t in r.json()["result"]["targets"]]

        look = app.state.engine.perception.method.second_look
        assert look is not None
        s = client.get("/v1/settings").json()
        assert s["conf_source"] == "model" and s["conf"] == pytest.approx(look.min_score)
        calibrated = confidences()
        assert calibrated and min(calibrated) >= look.min_score - 1e-6
        s = client.put("/v1/settings", json={"conf": 0.99}).json()
        assert (s["conf"], s["conf_source"]) == (0.99, "method_options")
        strict = confidences()
        assert len(strict) < len(calibrated) and all(c >= 0.99 for c in strict)
        s = client.put("/v1/settings", json={"conf": "model"}).json()
        assert s["conf_source"] == "model" and s["conf"] == pytest.approx(look.min_score)
        assert confidences() == calibrated
