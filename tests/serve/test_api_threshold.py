"""``conf`` in the settings is the loaded method's final threshold (docs/serve.md, "Settings"):
a PUT writes the method's own threshold option, ``"model"`` goes back to the model's
calibrated one, a method change moves the override, and the targets follow.

The perception here is a stand-in around a *real* pickpoint method (``tmppd``, ``ctd``) given
a model whose YAML carries its operating point, so the threshold a call applies is the one the
method's own code derives after the service's per-call ``reconfigure``.
"""

from __future__ import annotations

import json
import logging
import re
from types import SimpleNamespace

import numpy as np
import pytest

from pickpoint.pipeline import HarvestResult, PerceptionConfig
from pickpoint.pipeline.methods import get_method
from pickpoint.pipeline.methods.tmppd import TMPPD
from pickpoint.serve.config import settings_view

#: Detection confidences of the fake network; a call keeps those >= its threshold.
CONFS = (0.9, 0.7, 0.5, 0.3)
#: The operating points the fake models carry (their YAML's method_options).
CARRIED = {"tmppd": {"min_conf": 0.6}, "ctd": {"min_score": 0.8}}
NAMES = {"tmppd": dict(enumerate(("tomato_stem", "stem", "tomato", "immature"))),
         "ctd": {0: "ripe"}}  # fmt: skip


class ThresholdNet:
    """A network whose detections are :data:`CONFS`, gated by the ``conf`` it is run with."""

    def predict(self, x, conf, **kw):
        return [SimpleNamespace(conf=[c for c in CONFS if c >= conf])]


def _result(confs, method: str, frame_id: str) -> HarvestResult:
    n = len(confs)
    nan = np.full(n, np.nan)
    return HarvestResult.from_single_point(
        class_id=[0] * n, confidence=list(confs),
        xyxy=[[10 * i, 0, 10 * i + 8, 8] for i in range(n)],
        pick_xy=np.full((n, 2), np.nan), pick_confidence=nan, depth_m=nan,
        xyz_camera=np.full((n, 3), np.nan), xyz_base=np.full((n, 3), np.nan), distance_m=nan,
        order=[-1] * n, names={0: "target"}, pickable_ids=(0,), frame_id=frame_id,
        model=f"{method}-fake", method=method, image_size=(128, 96),
    )  # fmt: skip


class MethodPerception:
    """What the service uses of a HarvestPerception, around a real method checked against a
    model carrying :data:`CARRIED`. ``tmppd`` runs its own network call (``TMPPD.predict``);
    ``ctd`` needs depth for that, so it gates by its ``operating_point()``."""

    def __init__(self, config: PerceptionConfig):
        name = config.method or "tmppd"
        cls = get_method(name)
        self.config = config
        self.method = cls(config, NAMES[name])
        model = SimpleNamespace(model=SimpleNamespace(yaml={"method_options": CARRIED[name]}),
                                task=cls.task)  # fmt: skip
        self.method.check_model(model, f"{name}.pt")
        self.model_name, self.point_names = f"{name}-fake", cls.point_names
        self.rig, self.T_base_camera = None, np.eye(4)
        self.net, self.calls = ThresholdNet(), []

    def __call__(self, frame, frame_id=None):
        m = self.method
        if isinstance(m, TMPPD):
            confs = m.predict(self.net, np.zeros((8, 8, 3), np.uint8), 320).conf
        else:
            confs = [c for c in CONFS if c >= m.operating_point()[0]]
        self.calls.append({"config": self.config, "operating_point": m.operating_point()})
        return _result(confs, m.name, frame_id or "")


class Factory:
    def __init__(self):
        self.built: list[MethodPerception] = []

    def __call__(self, config):
        self.built.append(MethodPerception(config))
        return self.built[-1]


@pytest.fixture
def tmppd(make_client):
    """A client on the fake ``tmppd`` model (carried ``min_conf`` 0.6) and its factory."""
    return make_client(factory=Factory(), perception=PerceptionConfig(conf=0.4))


def _targets(client, frame_files, settings=None) -> int:
    data = {} if settings is None else {"settings": json.dumps(settings)}
    r = client.post("/v1/perceive", data=data,
                    files={"color": ("c.png", frame_files["color_png"], "image/png")})  # fmt: skip
    assert r.status_code == 200, r.text
    return len(r.json()["result"]["targets"])


def test_conf_is_the_models_operating_point_and_a_put_moves_it(tmppd, frame_files, caplog):
    client, factory = tmppd
    s = client.get("/v1/settings").json()
    assert (s["conf"], s["conf_source"], s["method"]) == (0.6, "model", "tmppd")
    assert _targets(client, frame_files) == 2  # 0.9, 0.7 >= the model's 0.6

    with caplog.at_level(logging.INFO, logger="pickpoint.serve"):
        r = client.put("/v1/settings", json={"conf": 0.45})
    assert r.status_code == 200, r.text
    assert (r.json()["conf"], r.json()["conf_source"]) == (0.45, "method_options")
    s = client.get("/v1/settings").json()
    assert (s["conf"], s["conf_source"]) == (0.45, "method_options")
    engine = client.app.state.engine
    assert (engine.config.conf, engine.config.method_options) == (0.45, {"min_conf": 0.45})
    (logged,) = [r.getMessage() for r in caplog.records if "settings changed" in r.getMessage()]
    assert "'conf': (0.6, 0.45)" in logged
    assert "'conf_source': ('model', 'method_options')" in logged

    assert _targets(client, frame_files) == 3  # 0.9, 0.7, 0.5
    p = factory.built[0]
    assert p.calls[-1]["operating_point"] == (0.45, "method_options")
    assert p.method.operating_point() == (0.6, "model")  # restored after the call

    r = client.put("/v1/settings", json={"conf": "model"})
    assert r.status_code == 200, r.text
    assert (r.json()["conf"], r.json()["conf_source"]) == (0.6, "model")
    assert engine.config.method_options is None and engine.config.conf == 0.45  # conf kept
    assert _targets(client, frame_files) == 2


def test_the_other_settings_keep_the_threshold_override(tmppd):
    client, _ = tmppd
    client.put("/v1/settings", json={"conf": 0.5})
    s = client.put("/v1/settings", json={"ordering": "top_down"}).json()
    assert (s["conf"], s["conf_source"], s["ordering"]) == (0.5, "method_options", "top_down")


@pytest.mark.parametrize(
    ("conf", "message"),
    [
        (0, r"^conf: tmppd method option min_conf: expected \(0.0, 1.0\], got 0.0$"),
        (1.5, r"^conf: PerceptionConfig.conf must be in \[0, 1\], got 1.5$"),
        (
            "high",
            r"^conf: expected a number in \[0, 1\] or 'model' \(the model's own "
            r"threshold\), got 'high'$",
        ),
        (None, r"^conf: "),
    ],
)
def test_a_refused_conf_is_422_and_changes_nothing(tmppd, conf, message):
    client, _ = tmppd
    client.put("/v1/settings", json={"conf": 0.5})
    r = client.put("/v1/settings", json={"conf": conf, "ordering": "top_down"})
    assert r.status_code == 422, r.text
    assert r.json()["error"]["type"] == "ConfigError"
    assert re.match(message, r.json()["error"]["message"]), r.json()["error"]
    s = client.get("/v1/settings").json()
    assert (s["conf"], s["conf_source"], s["ordering"]) == (0.5, "method_options", "nearest")


def test_a_method_change_moves_the_override_to_the_new_methods_option(tmppd):
    client, factory = tmppd
    engine = client.app.state.engine
    client.put("/v1/settings", json={"conf": 0.45})
    assert engine.config.method_options == {"min_conf": 0.45}
    # conf in the same PUT: written under ctd's option, tmppd's is dropped
    r = client.put("/v1/settings", json={"method": "ctd", "conf": 0.55})
    assert r.status_code == 200, r.text
    assert (r.json()["method"], r.json()["conf"], r.json()["conf_source"]) == (
        "ctd", 0.55, "method_options")  # fmt: skip
    assert engine.config.method_options == {"min_score": 0.55}
    assert [p.method.name for p in factory.built] == ["tmppd", "ctd"]
    # a method change alone: the old override does not leak, the new model's own applies
    r = client.put("/v1/settings", json={"method": "tmppd"})
    assert (r.json()["conf"], r.json()["conf_source"]) == (0.6, "model")
    assert engine.config.method_options is None
    r = client.put("/v1/settings", json={"method": "ctd"})
    assert (r.json()["conf"], r.json()["conf_source"]) == (0.8, "model")


def test_naming_the_loaded_method_keeps_the_override(tmppd):
    client, factory = tmppd
    client.put("/v1/settings", json={"conf": 0.45})  # method null: the model's own, tmppd
    r = client.put("/v1/settings", json={"method": "tmppd"})
    assert (r.json()["conf"], r.json()["conf_source"]) == (0.45, "method_options")
    assert len(factory.built) == 1


def test_per_request_conf_moves_the_threshold_of_that_request_only(tmppd, frame_files):
    client, factory = tmppd
    assert _targets(client, frame_files, {"conf": 0.25}) == 4
    assert factory.built[0].calls[-1]["operating_point"] == (0.25, "method_options")
    assert _targets(client, frame_files) == 2
    assert client.get("/v1/settings").json()["conf_source"] == "model"
    r = client.post("/v1/perceive", data={"settings": json.dumps({"conf": 0})},
                    files={"color": ("c.png", frame_files["color_png"], "image/png")})  # fmt: skip
    assert r.status_code == 422 and r.json()["error"]["message"].startswith("conf: tmppd")


def test_without_a_loaded_model_conf_is_the_configs_and_its_source_unknown():
    view = settings_view(PerceptionConfig(conf=0.3))
    assert (view["conf"], view["conf_source"]) == (0.3, None)
    view = settings_view(PerceptionConfig(conf=0.3), "ctd", (0.8, "model"))
    assert (view["conf"], view["conf_source"], view["method"]) == (0.8, "model", "ctd")


def test_the_published_settings_schema_takes_model_as_conf(client):
    body = client.get("/openapi.json").json()["paths"]["/v1/settings"]["put"]["requestBody"]
    conf = body["content"]["application/json"]["schema"]["properties"]["conf"]
    assert {"const": "model"} in conf["oneOf"]
    assert {"type": "number", "minimum": 0, "maximum": 1} in conf["oneOf"]
