"""The operator page in a real browser (docs/serve.md, "Operator page").

Debian's Chromium (``/usr/bin/chromium``, installed by ``make`` bootstrap) is driven by
Playwright against the real service, started with uvicorn on a free loopback port in a
background thread. The page is used as an operator would on the greenhouse tablet: upload a
synthetic RGB-D frame, read the targets table, change a setting, start and stop a session. The
page gets its bearer token from ``#token=...`` so every request is checked for it.

``PICKPOINT_UPDATE_SCREENSHOT=1`` also writes the page's screenshot to
``docs/images/operator-page.png`` (shown in the README); otherwise it goes to the test's
temporary folder only, so a test run leaves the working tree unchanged.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import threading
import time
import urllib.request
from pathlib import Path

import cv2
import pytest

CHROMIUM = Path("/usr/bin/chromium")
TOKEN = "page-test-token"
SCREENSHOT = Path(__file__).resolve().parents[2] / "docs" / "images" / "operator-page.png"
TABLET = {"width": 1280, "height": 800}  # a 10" tablet in landscape

if not CHROMIUM.exists():
    pytest.skip(
        "\n\n*** OPERATOR PAGE NOT TESTED: /usr/bin/chromium is missing. `make venv` installs it "
        "(apt-get install chromium); Playwright's own browser download is not used. ***\n",
        allow_module_level=True,
    )
sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is in the dev extra")
uvicorn = pytest.importorskip("uvicorn")


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _make_app(state_dir: Path, port: int, rig_path: Path):
    from pickpoint.serve.app import create_app
    from pickpoint.serve.config import ServeConfig

    return create_app(ServeConfig(port=port, token=TOKEN, state_dir=state_dir, rig_path=rig_path))


@pytest.fixture(scope="module")
def service(tmp_path_factory, scene):
    """Base URL of the service running in a background thread, configured with the scene's
    camera rig (``--rig``); stopped after the module."""
    port = _free_port()
    app = _make_app(tmp_path_factory.mktemp("serve-state"), port, scene["rig"])
    config = uvicorn.Config(
        app, host="127.0.0.1", port=port, log_level="warning", timeout_graceful_shutdown=2
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="page-test-uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            pytest.fail(f"the service did not start on 127.0.0.1:{port}")
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    thread.join(15)


def _get(base: str, path: str) -> dict:
    req = urllib.request.Request(base + path, headers={"Authorization": f"Bearer {TOKEN}"})
    with urllib.request.urlopen(req, timeout=30) as res:
        return json.loads(res.read())


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A synthetic frame as an operator would upload it (colour PNG + 16-bit depth PNG in mm),
    its camera rig, and the targets a direct in-process pipeline call finds on it."""
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.pipeline import HarvestPerception, default_weights

    frame = SceneGenerator(SynthParams(), 0).frame(0)
    rgbd = frame.rgbd_frame()
    folder = tmp_path_factory.mktemp("frame")
    color, depth, rig = folder / "color.png", folder / "depth.png", folder / "rig.yaml"
    assert cv2.imwrite(str(color), cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
    assert cv2.imwrite(str(depth), frame.depth_mm)
    rgbd.rig.save(rig)
    result = HarvestPerception(default_weights())(rgbd).to_dict()
    assert result["targets"], "pick a frame with targets: an empty table proves nothing"
    return {
        "color": color,
        "depth": depth,
        "rig": rig,
        "targets": result["targets"],
        "primary": result["primary_point"],
    }


@pytest.fixture()
def page(service):
    outside: list[str] = []
    errors: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(
            executable_path=str(CHROMIUM), headless=True, args=["--no-sandbox"]
        )
        context = browser.new_context(viewport=TABLET, device_scale_factor=1, has_touch=True)
        pg = context.new_page()
        pg.set_default_timeout(20_000)

        def _route(route):
            if route.request.url.startswith(service + "/") or route.request.url.startswith("ws"):
                route.continue_()
            else:  # the page must not reach anything but its own service (no CDN)
                outside.append(route.request.url)
                route.abort()

        pg.route("**/*", _route)
        pg.on("pageerror", lambda exc: errors.append(str(exc)))
        pg.goto(f"{service}/#token={TOKEN}")
        yield pg
        context.close()
        browser.close()
    assert not outside, f"the page fetched from outside its service: {outside}"
    assert not errors, f"JavaScript errors on the page: {errors}"


def tid(name: str) -> str:
    return f'[data-testid="{name}"]'


def test_operator_page_end_to_end(service, page, scene, tmp_path):
    expect = sync_api.expect
    n_expected = len(scene["targets"])

    # the token from #token= is taken and removed from the address bar
    expect(page.locator(tid("status-line"))).to_contain_text("success")
    assert "token" not in page.url

    # Start (and, at the end, Stop) change the session state on the page and in the service
    page.locator(tid("session-start")).click()
    expect(page.locator(tid("session-state"))).to_have_text("active")
    assert _get(service, "/v1/session")["active"] is True
    expect(page.locator(tid("status-line"))).to_contain_text("Session active")

    # upload a frame: the targets table fills with as many rows as the pipeline gives in-process
    page.locator(tid("upload-color")).set_input_files(str(scene["color"]))
    page.locator(tid("upload-depth")).set_input_files(str(scene["depth"]))
    page.locator(tid("upload-submit")).click()
    expect(page.locator(tid("upload-message"))).to_contain_text("target", timeout=30_000)
    expect(page.locator(tid("session-frames"))).to_have_text("1")
    rows = page.locator(f"{tid('targets-body')} {tid('target-row')}")
    expect(rows).to_have_count(n_expected)
    expect(page.locator(tid("target-count"))).to_have_text(str(n_expected))
    # the first harvest target heads the table with its base-frame point in metres, 3 decimals
    (head,) = [t for t in scene["targets"] if t["order"] == 0]
    xyz = head["points"][scene["primary"]]["xyz_base"]
    cells = rows.nth(0).locator("td").all_inner_texts()
    assert cells[0] == "1" and cells[1].startswith(head["class_name"])
    assert cells[3:6] == [f"{v:.3f}" for v in xyz]
    expect(page.locator(tid("overlay-image"))).to_be_visible()
    assert page.locator(tid("overlay-image")).evaluate("img => img.naturalWidth") == 640
    expect(page.locator(tid("yield-row")).first).to_be_visible()
    expect(page.locator(tid("obstacle-status"))).not_to_be_empty()

    # settings: a bad value shows the service's 422 message inline, a good one is applied
    page.locator(tid("settings-toggle")).click()
    expect(page.locator(tid("settings-panel"))).to_be_visible()
    expect(page.locator(tid("setting-conf"))).not_to_have_value("")
    # the shipped model's own calibrated threshold, shown with its source
    calibrated = _get(service, "/v1/settings")
    assert calibrated["conf_source"] == "model"
    expect(page.locator(tid("setting-conf-source"))).to_contain_text("model's own")
    expect(page.locator(tid("settings-conf-model"))).to_be_disabled()
    page.locator(tid("setting-conf")).fill("1.5")
    page.locator(tid("settings-apply")).click()
    expect(page.locator(tid("settings-error"))).to_contain_text("conf")
    assert _get(service, "/v1/settings")["conf"] != 1.5
    page.locator(tid("setting-conf")).fill("0.55")
    page.locator(tid("settings-apply")).click()
    expect(page.locator(tid("settings-message"))).to_contain_text("Saved")
    expect(page.locator(tid("settings-error"))).to_be_empty()
    assert _get(service, "/v1/settings")["conf"] == pytest.approx(0.55)
    assert _get(service, "/v1/settings")["conf_source"] == "method_options"
    expect(page.locator(tid("setting-conf-source"))).to_contain_text("set here")
    # another setting alone leaves the threshold as it is; the button goes back to the model's
    page.locator(tid("setting-ordering")).select_option("top_down")
    with page.expect_response(lambda r: r.url.endswith("/v1/settings")
                              and r.request.method == "PUT") as put:  # fmt: skip
        page.locator(tid("settings-apply")).click()
    assert "conf" not in json.loads(put.value.request.post_data)  # unchanged: not sent
    now = _get(service, "/v1/settings")
    assert now["ordering"] == "top_down" and now["conf"] == pytest.approx(0.55)
    page.locator(tid("settings-conf-model")).click()
    expect(page.locator(tid("setting-conf-source"))).to_contain_text("model's own")
    back = _get(service, "/v1/settings")
    assert (back["conf"], back["conf_source"]) == (calibrated["conf"], "model")
    expect(page.locator(tid("setting-conf"))).to_have_value(str(calibrated["conf"]))

    # tablet ergonomics: touch targets of 48 px or more, base font of 18 px or more
    sizes = page.evaluate(
        """() => [...document.querySelectorAll('button, input, select')]
                .filter(e => e.offsetParent !== null && e.type !== 'checkbox')
                .map(e => [e.dataset.testid, e.getBoundingClientRect().height])"""
    )
    assert sizes and all(h >= 48 for _, h in sizes), sizes
    font = page.evaluate("() => parseFloat(getComputedStyle(document.body).fontSize)")
    assert font >= 18

    shot = tmp_path / "operator-page.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.stat().st_size > 10_000
    if os.environ.get("PICKPOINT_UPDATE_SCREENSHOT") == "1":
        SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, SCREENSHOT)

    page.locator(tid("session-stop")).click()
    expect(page.locator(tid("session-state"))).to_have_text("stopped")
    assert _get(service, "/v1/session")["active"] is False


def test_stream_connects_with_query_token(page):
    """A browser cannot set headers on a WebSocket: the page passes the token in the query
    and the service accepts it there (``?access_token=``, RFC 6750 §2.3)."""
    sync_api.expect(page.locator(tid("stream-status"))).to_contain_text("live", timeout=15_000)
