"""GET/PUT /v1/settings (validated like the YAML config, logged), per-request settings, and
the session routes backed by the harvest log."""

from __future__ import annotations

import json
import logging

import pytest

from pickpoint.robot.harvest.log import HarvestLog
from pickpoint.robot.harvest.records import AttemptRecord
from pickpoint.serve.session import LOG_FILE


def _color(frame_files):
    return {"color": ("c.png", frame_files["color_png"], "image/png")}


def test_settings_default_view(client):
    # the fake's method cannot say which threshold it applies: conf_source null
    assert client.get("/v1/settings").json() == {
        "working_distance_m": [0.3, 1.0], "conf": 0.4, "conf_source": None, "method": "starbl",
        "ordering": "nearest",
    }  # fmt: skip


def test_put_settings_changes_the_perception_and_is_logged(make_client, frame_files, caplog):
    client, factory = make_client()
    with caplog.at_level(logging.INFO, logger="pickpoint.serve"):
        r = client.put("/v1/settings", json={"conf": 0.6, "working_distance_m": [0.25, 0.8],
                                             "ordering": "top_down"})  # fmt: skip
    assert r.status_code == 200, r.text
    assert r.json() == {"working_distance_m": [0.25, 0.8], "conf": 0.6, "conf_source": None,
                        "method": "starbl", "ordering": "top_down"}  # fmt: skip
    assert client.get("/v1/settings").json()["conf"] == 0.6
    logged = [rec.getMessage() for rec in caplog.records if "settings changed" in rec.getMessage()]
    assert len(logged) == 1 and "conf" in logged[0] and "0.6" in logged[0]
    client.post("/v1/perceive", files=_color(frame_files))
    call = factory.built[0].calls[-1]
    cfg = call["config"]
    assert (cfg.conf, cfg.near_mm, cfg.far_mm, cfg.ordering) == (0.6, 250.0, 800.0, "top_down")
    assert call["method_config"] is cfg  # the method sees the same settings


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"conf": 1.5}, "conf"),
        ({"conf": "high"}, "conf"),
        ({"ordering": "random"}, "ordering"),
        ({"working_distance_m": [1.0, 0.3]}, "working_distance_m"),
        ({"working_distance_m": 0.5}, "working_distance_m"),
        ({"method": "nope"}, "method"),
        ({"method": "mymodule:Evil"}, "method"),
        ({"imgsz": 320}, "imgsz"),
    ],
)
def test_bad_settings_are_422_naming_the_field_and_change_nothing(client, body, field):
    r = client.put("/v1/settings", json=body)
    assert r.status_code == 422, r.text
    err = r.json()["error"]
    assert err["type"] == "ConfigError"
    assert err["message"].startswith(field), err["message"]
    assert client.get("/v1/settings").json()["conf"] == 0.4


def test_put_settings_body_must_be_json(client):
    r = client.put("/v1/settings", content=b"{conf", headers={"content-type": "application/json"})
    assert r.status_code == 422 and "JSON" in r.json()["error"]["message"]


def test_method_change_builds_another_perception(make_client):
    client, factory = make_client()
    r = client.put("/v1/settings", json={"method": "ctd"})
    assert r.status_code == 200 and r.json()["method"] == "ctd"
    assert [p.config.method for p in factory.built] == [None, "ctd"]
    assert client.get("/v1/models").json()["loaded"]["method"] == "ctd"


def test_per_request_settings_apply_to_that_request_only(make_client, frame_files):
    client, factory = make_client()
    r = client.post("/v1/perceive", files=_color(frame_files),
                    data={"settings": json.dumps({"conf": 0.9})})  # fmt: skip
    assert r.status_code == 200
    client.post("/v1/perceive", files=_color(frame_files))
    confs = [c["config"].conf for c in factory.built[0].calls]
    assert confs == [0.9, 0.4]
    assert factory.built[0].config.conf == 0.4  # restored
    r = client.post("/v1/perceive", files=_color(frame_files),
                    data={"settings": json.dumps({"conf": -1})})  # fmt: skip
    assert r.status_code == 422 and r.json()["error"]["message"].startswith("conf")


def test_session_start_stop_counts_and_logs(make_client, frame_files, tmp_path):
    client, _ = make_client(state_dir=tmp_path / "st")
    idle = client.get("/v1/session").json()
    assert idle["active"] is False and idle["session_id"] is None
    started = client.post("/v1/session/start").json()
    assert started["active"] is True and started["frames"] == 0 and started["tally"] == {}
    sid = started["session_id"]
    for _ in range(2):
        client.post("/v1/perceive", files=_color(frame_files))
    state = client.get("/v1/session").json()
    assert state["frames"] == 2 and state["targets"] == 6
    assert state["tally"] == {"non-pickable": 2, "pickable": 4}
    assert state["success"] == {"attempts": 0, "successes": 0, "rate": None}
    db = tmp_path / "st" / LOG_FILE
    with HarvestLog(db) as log:  # the robot logs picking attempts into the same session
        info = log.session(sid)
        assert info.method == "starbl" and info.model == "fake-model"
        frames = log.frames(sid)
        assert len(frames) == 2
        rows = log.targets(frames[0]["id"])
        assert [(t["kind"], round(t["x"], 3)) for t in rows] == [
            ("pickable", 0.5),
            ("pickable", 0.6),
        ]
        log.add_attempt(sid, AttemptRecord(0, 1, True, None, (0.5, 0.1, 1.0), 5.0, 3.0))
        log.add_attempt(sid, AttemptRecord(1, 1, False, "slip", (0.6, 0.1, 1.0), 5.0, 3.0))
    state = client.get("/v1/session").json()
    assert state["success"] == {"attempts": 2, "successes": 1, "rate": 0.5}
    stopped = client.post("/v1/session/stop").json()
    assert stopped["active"] is False and stopped["frames"] == 2
    with HarvestLog(db) as log:
        assert log.session(sid).ended_utc is not None


def test_session_conflicts_are_409(client):
    r = client.post("/v1/session/stop")
    assert r.status_code == 409 and r.json()["error"]["type"] == "SessionConflictError"
    assert client.post("/v1/session/start").status_code == 200
    r = client.post("/v1/session/start")
    assert r.status_code == 409 and "already active" in r.json()["error"]["message"]


def test_new_session_restarts_the_tally(client, frame_files):
    client.post("/v1/perceive", files=_color(frame_files))
    assert client.get("/v1/session").json()["tally"] == {"non-pickable": 1, "pickable": 2}
    client.post("/v1/session/start")
    r = client.post("/v1/perceive", files=_color(frame_files))
    assert r.json()["tally"] == {"non-pickable": 1, "pickable": 2}
