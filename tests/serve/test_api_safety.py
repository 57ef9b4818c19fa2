"""Refusals: body size (413), content type and magic bytes (415), decompression bombs (413),
bearer token (401), a full queue (503 + Retry-After), JSON errors without tracebacks, CORS,
and the loopback/token rule of ``pickpoint serve``."""

from __future__ import annotations

import io
import struct
import threading
import zlib

import numpy as np
import pytest
from starlette.testclient import WebSocketDenialResponse

from pickpoint.cli import main
from pickpoint.errors import ConfigError
from pickpoint.serve import ServeConfig
from tests.serve.conftest import FakeFactory, npy_bytes


def _color(frame_files):
    return {"color": ("c.png", frame_files["color_png"], "image/png")}


def png_header_only(width: int, height: int, bit_depth: int = 8, color_type: int = 2) -> bytes:
    """A PNG signature + valid IHDR declaring ``width x height`` + one tiny IDAT + IEND."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
            + chunk(b"IEND", b""))  # fmt: skip


def jpeg_header_only(width: int, height: int) -> bytes:
    sof = b"\xff\xc0" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"
    return (
        b"\xff\xd8\xff\xe0"
        + struct.pack(">H", 16)
        + b"JFIF\0\1\1\0\0\1\0\1\0\0"
        + sof
        + b"\xff\xd9"
    )


# ---- 413 ------------------------------------------------------------------------------------
def test_content_length_past_the_limit_is_413_before_reading(make_client, frame_files):
    client, factory = make_client(max_upload_bytes=1000)
    r = client.post("/v1/perceive", files=_color(frame_files))
    assert r.status_code == 413
    err = r.json()["error"]
    assert err["type"] == "UploadTooLargeError" and "1000 bytes" in err["message"]
    assert factory.built[0].calls == []


def test_streamed_body_past_the_limit_is_413(make_client):
    client, factory = make_client(max_upload_bytes=4096)

    def chunks():  # no Content-Length: chunked transfer
        for _ in range(10):
            yield b"x" * 1024

    r = client.post("/v1/perceive", content=chunks(),
                    headers={"content-type": "multipart/form-data; boundary=abc"})  # fmt: skip
    assert r.status_code == 413
    assert r.json()["error"]["type"] == "UploadTooLargeError"
    assert "at least" in r.json()["error"]["message"]


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_decompression_bomb_header_is_refused_before_decoding(client, kind):
    data = png_header_only(30000, 30000) if kind == "png" else jpeg_header_only(30000, 30000)
    ctype = "image/png" if kind == "png" else "image/jpeg"
    r = client.post("/v1/perceive", files={"color": ("bomb", data, ctype)})
    assert r.status_code == 413
    err = r.json()["error"]
    assert err["type"] == "ImageTooLargeError"
    assert "30000x30000" in err["message"] and "'color'" in err["message"]


def _npy_header(h: int, w: int) -> bytes:
    """Only the header of a (h, w) uint16 .npy (the data is missing: it must not be read)."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<u2", "fortran_order": False,
                                               "shape": (h, w)})  # fmt: skip
    return buf.getvalue()


def test_npy_depth_header_too_large_is_refused(client, frame_files):
    depth = ("d.npy", _npy_header(20000, 20000), "application/octet-stream")
    r = client.post("/v1/perceive", files={**_color(frame_files), "depth": depth})
    assert r.status_code == 413
    msg = r.json()["error"]["message"]
    assert "20000x20000" in msg and "'depth'" in msg


def test_pickled_npy_is_refused(client, frame_files):
    buf = io.BytesIO()
    np.save(buf, np.array([[{"a": 1}]], dtype=object), allow_pickle=True)
    depth = ("d.npy", buf.getvalue(), "application/octet-stream")
    r = client.post("/v1/perceive", files={**_color(frame_files), "depth": depth})
    assert r.status_code == 422
    assert "uint16" in r.json()["error"]["message"]


def test_limit_of_max_pixels_is_configurable(make_client, frame_files):
    client, _ = make_client(max_pixels=100)  # the 128 x 96 frame is 12288 pixels
    r = client.post("/v1/perceive", files=_color(frame_files))
    assert r.status_code == 413 and "128x96" in r.json()["error"]["message"]


# ---- 415 ------------------------------------------------------------------------------------
def test_not_multipart_is_415(client):
    r = client.post("/v1/perceive", json={"color": "x"})
    assert r.status_code == 415
    assert "multipart/form-data" in r.json()["error"]["message"]


def test_wrong_magic_bytes_is_415(client):
    r = client.post(
        "/v1/perceive", files={"color": ("c.png", b"GIF89a" + b"\0" * 100, "image/png")}
    )
    assert r.status_code == 415
    err = r.json()["error"]
    assert err["type"] == "UnsupportedMediaError" and "'color'" in err["message"]
    assert "47 49 46" in err["message"]  # the first bytes are named


def test_wrong_declared_content_type_is_415(client, frame_files):
    r = client.post(
        "/v1/perceive", files={"color": ("c.png", frame_files["color_png"], "text/html")}
    )
    assert r.status_code == 415 and "text/html" in r.json()["error"]["message"]


def test_npy_is_not_accepted_as_colour(client):
    r = client.post("/v1/perceive", files={"color": ("c.npy", npy_bytes(np.zeros((4, 4), np.uint8)),
                                                     "application/octet-stream")})  # fmt: skip
    assert r.status_code == 415


# ---- 401 ------------------------------------------------------------------------------------
ROUTES = [("get", "/v1/models"), ("get", "/v1/settings"), ("put", "/v1/settings"),
          ("get", "/v1/session"), ("post", "/v1/session/start"), ("post", "/v1/session/stop"),
          ("post", "/v1/perceive"), ("get", "/v1/frames/0123456789abcdef/overlay.png")]  # fmt: skip


def test_every_v1_route_needs_the_token(make_client):
    client, _ = make_client(token="s3cret")
    for method, path in ROUTES:
        for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "s3cret"}):
            r = client.request(method, path, headers=headers)
            assert r.status_code == 401, (method, path, headers)
            assert r.json()["error"]["type"] == "AuthError"
            assert r.headers["www-authenticate"] == "Bearer"
    assert client.get("/healthz").status_code == 200  # liveness stays open
    ok = client.get("/v1/settings", headers={"Authorization": "Bearer s3cret"})
    assert ok.status_code == 200 and ok.json()["conf"] == 0.4


def test_websocket_needs_the_token(make_client):
    client, _ = make_client(token="s3cret")
    with pytest.raises(WebSocketDenialResponse) as info:
        with client.websocket_connect("/v1/stream"):
            pass
    assert info.value.status_code == 401
    assert info.value.json()["error"]["type"] == "AuthError"
    with client.websocket_connect("/v1/stream", headers={"Authorization": "Bearer s3cret"}):
        pass
    with client.websocket_connect("/v1/stream?access_token=s3cret"):
        pass


# ---- 503 ------------------------------------------------------------------------------------
def test_full_queue_is_503_with_retry_after(make_client, frame_files):
    gate = threading.Event()
    client, factory = make_client(factory=FakeFactory(gate), queue_bound=2, retry_after_s=3)
    results: list = []

    def post():
        results.append(client.post("/v1/perceive", files=_color(frame_files)))

    threads = [threading.Thread(target=post) for _ in range(2)]
    for t in threads:
        t.start()
    assert factory.built[0].started.wait(10)
    engine = client.app.state.engine
    for _ in range(200):  # both admitted: one running, one waiting
        if engine.pending == 2:
            break
        threading.Event().wait(0.02)
    assert engine.pending == 2
    r = client.post("/v1/perceive", files=_color(frame_files))
    assert r.status_code == 503
    assert r.headers["retry-after"] == "3"
    assert (
        r.json()["error"]["type"] == "QueueFullError" and "bound 2" in r.json()["error"]["message"]
    )
    assert client.get("/healthz").status_code == 200  # the event loop is not blocked
    gate.set()
    for t in threads:
        t.join(20)
    assert [x.status_code for x in results] == [200, 200]
    assert engine.pending == 0


# ---- errors ---------------------------------------------------------------------------------
def test_internal_error_is_json_500_without_traceback(make_client, frame_files, caplog):
    class Broken(FakeFactory):
        def __call__(self, config):
            p = super().__call__(config)

            def boom(frame, frame_id=None):
                raise ZeroDivisionError("secret internals")

            p.__class__ = type("BrokenPerception", (type(p),), {"__call__": staticmethod(boom)})
            return p

    client, _ = make_client(factory=Broken(), raise_server_exceptions=False)
    with caplog.at_level("ERROR", logger="pickpoint.serve"):
        r = client.post("/v1/perceive", files=_color(frame_files))
    assert r.status_code == 500
    err = r.json()["error"]
    assert err["type"] == "InternalError" and "ZeroDivisionError" in err["message"]
    assert "Traceback" not in r.text and "secret internals" not in r.text
    assert any("Traceback" in (rec.exc_text or "") or rec.exc_info for rec in caplog.records)


def test_unknown_route_and_method_are_json(client):
    r = client.get("/v1/nothing")
    assert r.status_code == 404 and r.json()["error"]["type"] == "HTTPException"
    r = client.delete("/v1/settings")
    assert r.status_code == 405 and "error" in r.json()


# ---- CORS and exposure ------------------------------------------------------------------------
def test_cors_is_off_by_default_and_on_for_named_origins(make_client):
    client, _ = make_client()
    r = client.get("/v1/settings", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers
    client, _ = make_client(cors_origins=("http://tablet.local",))
    r = client.get("/v1/settings", headers={"Origin": "http://tablet.local"})
    assert r.headers["access-control-allow-origin"] == "http://tablet.local"
    r = client.get("/v1/settings", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers


def test_non_loopback_host_needs_a_token():
    assert ServeConfig().host == "127.0.0.1"
    ServeConfig(host="::1").check_exposure()
    ServeConfig(host="localhost").check_exposure()
    ServeConfig(host="0.0.0.0", token="t").check_exposure()
    with pytest.raises(ConfigError, match="--token"):
        ServeConfig(host="0.0.0.0").check_exposure()
    with pytest.raises(ConfigError, match="--token"):
        ServeConfig(host="192.168.1.5").check_exposure()


def test_serve_command_refuses_exposed_host_without_token(capsys, monkeypatch):
    monkeypatch.delenv("PICKPOINT_TOKEN", raising=False)
    assert main(["serve", "--host", "0.0.0.0", "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "0.0.0.0" in err and "--token" in err and "PICKPOINT_TOKEN" in err


def test_help_stays_free_of_fastapi_and_torch():
    import subprocess
    import sys

    code = (
        "import sys; from pickpoint.cli import build_parser; build_parser(); "
        "print(sorted(m for m in ('fastapi', 'uvicorn', 'torch') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
