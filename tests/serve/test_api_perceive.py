"""POST /v1/perceive, the overlay route, models, health, the page and the OpenAPI document."""

from __future__ import annotations

import json

import cv2
import numpy as np

from pickpoint.pipeline import json_schema
from tests.serve.conftest import fixed_result, npy_bytes, png_bytes


def _post(client, files, data=None, **kw):
    return client.post("/v1/perceive", files=files, data=data or {}, **kw)


def test_healthz_reports_the_loaded_model(client):
    r = client.get("/healthz")
    assert r.status_code == 200
    assert r.json() == {"status": "ok", "model_loaded": True}


def test_perceive_color_and_depth_returns_the_result_json_exactly(make_client, frame_files):
    client, factory = make_client()
    files = {"color": ("c.png", frame_files["color_png"], "image/png"),
             "depth": ("d.png", frame_files["depth_png"], "image/png")}  # fmt: skip
    r = _post(client, files)
    assert r.status_code == 200, r.text
    body = r.json()
    fid = body["frame_id"]
    assert len(fid) == 16 and all(c in "0123456789abcdef" for c in fid)
    assert body["overlay_url"] == f"/v1/frames/{fid}/overlay.png"
    assert body["result"] == json.loads(fixed_result(fid).to_json())
    assert body["result"]["schema"] == "pickpoint.harvest_result/2"
    assert body["tally"] == {"non-pickable": 1, "pickable": 2}
    call = factory.built[0].calls[0]
    frame = call["frame"]
    np.testing.assert_array_equal(frame.color, frame_files["color"])
    np.testing.assert_array_equal(frame.depth, frame_files["depth"])
    # a second frame adds to the tally
    r2 = _post(client, files)
    assert r2.json()["tally"] == {"non-pickable": 2, "pickable": 4}
    assert r2.json()["frame_id"] != fid


def test_perceive_npy_depth_and_jpeg_colour(make_client, frame_files):
    client, factory = make_client()
    ok, jpg = cv2.imencode(".jpg", frame_files["color"])
    depth = np.arange(96 * 128, dtype=np.uint16).reshape(96, 128) + 1
    files = {"color": ("c.jpg", jpg.tobytes(), "image/jpeg"),
             "depth": ("d.npy", npy_bytes(depth), "application/octet-stream")}  # fmt: skip
    r = _post(client, files)
    assert r.status_code == 200, r.text
    frame = factory.built[0].calls[0]["frame"]
    assert frame.color.shape == (96, 128, 3)
    np.testing.assert_array_equal(frame.depth, depth)


def test_perceive_colour_only_passes_an_rgb_array(make_client, frame_files):
    client, factory = make_client()
    r = _post(client, {"color": ("c.png", frame_files["color_png"], "image/png")})
    assert r.status_code == 200
    np.testing.assert_array_equal(factory.built[0].calls[0]["frame"], frame_files["color"])


def test_perceive_rgbd_png_is_read_as_rgb_plus_depth_code(make_client):
    client, factory = make_client()
    rgbd = np.zeros((40, 50, 4), np.uint8)
    rgbd[..., 0], rgbd[..., 1], rgbd[..., 2] = 10, 20, 30  # R, G, B
    rgbd[..., 3] = np.arange(50, dtype=np.uint8)[None, :]  # depth code
    from pickpoint.rgbd import to_network_order

    data = png_bytes(to_network_order(rgbd))  # the file stores B, G, R, D
    r = _post(client, {"rgbd": ("f.png", data, "image/png")})
    assert r.status_code == 200, r.text
    np.testing.assert_array_equal(factory.built[0].calls[0]["frame"], rgbd)


def test_perceive_rig_and_hand_eye_fields_reach_the_perception(make_client, frame_files):
    client, factory = make_client()
    rig = {"fx": 100.0, "fy": 100.0, "cx": 63.5, "cy": 47.5, "width": 128, "height": 96}
    T = [[1, 0, 0, 0.1], [0, 1, 0, 0], [0, 0, 1, 0.2], [0, 0, 0, 1]]
    files = {"color": ("c.png", frame_files["color_png"], "image/png"),
             "depth": ("d.png", frame_files["depth_png"], "image/png")}  # fmt: skip
    r = _post(client, files, {"rig": json.dumps(rig), "hand_eye": f"T_base_camera: {T}"})
    assert r.status_code == 200, r.text
    p = factory.built[0]
    call = p.calls[0]
    assert call["frame"].rig.color.fx == 100.0
    np.testing.assert_allclose(call["T"], np.array(T, float))
    np.testing.assert_allclose(p.T_base_camera, np.eye(4))  # restored after the call


def test_perceive_bad_hand_eye_is_422_naming_the_field(client, frame_files):
    T = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # scaled
    r = _post(client, {"color": ("c.png", frame_files["color_png"], "image/png")},
              {"hand_eye": json.dumps(T)})  # fmt: skip
    assert r.status_code == 422
    err = r.json()["error"]
    assert err["type"] == "CalibrationError"
    assert "hand_eye" in err["message"] and "orthonormal" in err["message"]


def test_perceive_bad_rig_is_422_naming_the_field(client, frame_files):
    r = _post(client, {"color": ("c.png", frame_files["color_png"], "image/png")},
              {"rig": json.dumps({"fx": -1, "fy": 1, "cx": 1, "cy": 1, "width": 2,
                                  "height": 2})})  # fmt: skip
    assert r.status_code == 422
    assert r.json()["error"]["type"] == "CalibrationError"
    assert "rig" in r.json()["error"]["message"] and "fx" in r.json()["error"]["message"]


def test_perceive_needs_colour_or_rgbd_and_names_unknown_fields(client, frame_files):
    r = _post(client, {"depth": ("d.png", frame_files["depth_png"], "image/png")})
    assert r.status_code == 422 and "color" in r.json()["error"]["message"]
    r = _post(client, {"color": ("c.png", frame_files["color_png"], "image/png")},
              {"path": "/etc/passwd"})  # fmt: skip
    assert r.status_code == 422
    assert r.json()["error"]["message"].startswith("path: unknown form field")


def test_depth_of_wrong_dtype_or_size_is_422(client, frame_files):
    color = ("c.png", frame_files["color_png"], "image/png")
    r = _post(client, {"color": color, "depth": ("d.npy", npy_bytes(np.ones((96, 128), np.float32)),
                                                 "application/octet-stream")})  # fmt: skip
    assert r.status_code == 422 and r.json()["error"]["type"] == "DTypeError"
    assert "uint16" in r.json()["error"]["message"]
    small = png_bytes(np.full((10, 10), 500, np.uint16))
    r = _post(client, {"color": color, "depth": ("d.png", small, "image/png")})
    assert r.status_code == 422 and r.json()["error"]["type"] == "ShapeError"


def test_overlay_of_a_recent_frame_is_a_png_of_the_frame_size(client, frame_files):
    r = _post(client, {"color": ("c.png", frame_files["color_png"], "image/png")})
    url = r.json()["overlay_url"]
    o = client.get(url)
    assert o.status_code == 200 and o.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(o.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (96, 128, 3)
    assert not np.array_equal(img[..., ::-1], frame_files["color"])  # something was drawn


def test_overlay_unknown_and_malformed_ids(client):
    r = client.get("/v1/frames/0123456789abcdef/overlay.png")
    assert r.status_code == 404 and r.json()["error"]["type"] == "NotFoundError"
    r = client.get("/v1/frames/..%2F..%2Fetc/overlay.png")
    assert r.status_code in (404, 422) and "error" in r.json()
    r = client.get("/v1/frames/XYZ/overlay.png")
    assert r.status_code == 422 and "frame_id" in r.json()["error"]["message"]


def test_overlay_cache_is_bounded(make_client, frame_files):
    client, _ = make_client(frame_cache=2)
    ids = [_post(client, {"color": ("c.png", frame_files["color_png"], "image/png")}).json()
           ["frame_id"] for _ in range(3)]  # fmt: skip
    assert client.get(f"/v1/frames/{ids[0]}/overlay.png").status_code == 404
    assert client.get(f"/v1/frames/{ids[2]}/overlay.png").status_code == 200


def test_models_lists_packaged_weights_and_the_loaded_model(client):
    body = client.get("/v1/models").json()
    assert body["loaded"] == {"model": "fake-model", "method": "starbl", "point_names": ["cut"]}
    # other tests register their own methods in the same process: the shipped four are there
    assert {"starbl", "ctd", "tmppd", "scm"} <= set(body["methods"])
    files = {w["method"]: w for w in body["weights"]}
    assert files["starbl"]["file"] == "starbl-yolo-synth.pt" and files["starbl"]["available"]


def test_openapi_declares_the_harvest_result_schema(client):
    doc = client.get("/openapi.json").json()
    comps = doc["components"]["schemas"]
    schema = json_schema()
    assert comps["HarvestResult"]["properties"].keys() == schema["properties"].keys()
    assert set(schema["$defs"]) <= {k.removeprefix("HarvestResult_") for k in comps}
    text = json.dumps(doc)
    assert "#/$defs/" not in text
    ok = doc["paths"]["/v1/perceive"]["post"]["responses"]["200"]["content"]["application/json"]
    assert ok["schema"]["$ref"] == "#/components/schemas/PerceiveResponse"
    assert comps["PerceiveResponse"]["properties"]["result"]["$ref"].endswith("/HarvestResult")
    form = doc["paths"]["/v1/perceive"]["post"]["requestBody"]["content"]["multipart/form-data"]
    assert {"color", "depth", "rgbd", "settings", "rig", "hand_eye"} <= set(
        form["schema"]["properties"]
    )


def test_index_and_static_serve_the_package_folder_only(client):
    from pickpoint.serve.app import STATIC_DIR

    r = client.get("/")
    if (STATIC_DIR / "index.html").is_file():
        assert r.status_code == 200 and "text/html" in r.headers["content-type"]
    else:
        assert r.status_code == 404 and r.json()["error"]["type"] == "NotFoundError"
    for path in ("/static/../app.py", "/static/%2e%2e/app.py", "/static/..%2Fapp.py",
                 "/static/no-such-file.js"):  # fmt: skip
        r = client.get(path)
        assert r.status_code == 404, path
        assert "def create_app" not in r.text
