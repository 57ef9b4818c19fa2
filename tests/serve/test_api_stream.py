"""WS /v1/stream: results pushed as frames are processed, per-client bounded buffers that drop
the oldest message and say how many were dropped, and the folder replay source."""

from __future__ import annotations

import asyncio

import numpy as np

from pickpoint.rgbd import RGBDFrame
from pickpoint.serve.stream import Hub, Subscriber


def test_subscriber_drops_oldest_and_counts():
    sub = Subscriber(3)
    for i in range(10):
        sub.offer({"frame_id": str(i)})
    assert sub.dropped == 7 and len(sub.buffer) == 3

    async def drain():
        return [await sub.next() for _ in range(3)]

    got = asyncio.run(drain())
    assert [m["frame_id"] for m in got] == ["7", "8", "9"]
    assert {m["dropped"] for m in got} == {7}


def test_hub_never_blocks_on_a_client_that_does_not_read():
    hub = Hub(buffer=2)
    slow, other = hub.subscribe(), hub.subscribe()
    for i in range(1000):
        hub.publish({"frame_id": str(i)})
    assert hub.published == 1000
    assert (slow.dropped, len(slow.buffer)) == (998, 2)  # memory stays bounded
    hub.unsubscribe(other)
    hub.publish({"frame_id": "x"})
    assert other.dropped == 998 and slow.dropped == 999


def test_uploads_are_pushed_to_the_stream(make_client, frame_files):
    client, _ = make_client()
    with client.websocket_connect("/v1/stream") as ws:
        r = client.post("/v1/perceive", files={"color": ("c.png", frame_files["color_png"],
                                                         "image/png")})  # fmt: skip
        msg = ws.receive_json()
    assert set(msg) == {"frame_id", "result", "tally", "dropped"}
    assert msg["frame_id"] == r.json()["frame_id"]
    assert msg["result"] == r.json()["result"]
    assert msg["tally"] == {"non-pickable": 1, "pickable": 2}
    assert msg["dropped"] == 0


def test_slow_websocket_client_drops_frames_and_is_told(make_client):
    client, _ = make_client(stream_buffer=4)
    hub = client.app.state.hub
    with client.websocket_connect("/v1/stream") as ws:
        # 12 frames published while the client reads nothing (one burst on the event loop,
        # so the sender cannot drain in between): its buffer of 4 keeps the newest 4
        client.portal.call(_burst, hub, 12)
        got = [ws.receive_json() for _ in range(4)]
        assert [m["frame_id"] for m in got] == ["f8", "f9", "f10", "f11"]
        assert [m["dropped"] for m in got] == [8, 8, 8, 8]
        client.portal.call(_burst, hub, 1, "g")
        later = ws.receive_json()
        assert later["frame_id"] == "g0" and later["dropped"] == 8  # a count so far
    assert len(hub.subscribers) == 0  # the disconnected client is forgotten


async def _burst(hub, n, prefix="f"):
    for i in range(n):
        hub.publish({"frame_id": f"{prefix}{i}", "result": {}, "tally": {}})


def test_folder_replay_streams_its_frames(make_client, tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    rng = np.random.default_rng(1)
    stems = ["a", "b", "c"]
    for s in stems:
        color = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
        RGBDFrame(color, np.full((48, 64), 700, np.uint16)).save(
            folder / f"{s}_color.png", folder / f"{s}_depth.png"
        )
    client, factory = make_client(replay=folder, fps=40.0)
    with client.websocket_connect("/v1/stream") as ws:
        msgs = [ws.receive_json() for _ in range(4)]
    sources = [m["result"]["frame_id"] for m in msgs]
    assert all(s in stems for s in sources)
    assert sources[1:4] != [sources[0]] * 3  # the folder advances
    calls = factory.built[0].calls
    assert isinstance(calls[0]["frame"], RGBDFrame) and calls[0]["frame"].depth[0, 0] == 700
    r = client.get(f"/v1/frames/{msgs[0]['frame_id']}/overlay.png")
    assert r.status_code == 200
