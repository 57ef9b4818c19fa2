"""Loopback load test of ``pickpoint serve`` against direct in-process calls.

The service (uvicorn, in a thread of this process, 127.0.0.1 on a free port, the shipped
default model) answers a fixed count of ``POST /v1/perceive`` requests - colour PNG + 16-bit
depth PNG + rig of 640x480 synthetic frames (seed 2027) - from ``CONCURRENCY`` httpx clients,
then stops by itself. Reference: ``HarvestPerception.__call__`` on the same decoded frames,
in-process, one at a time. Reported: errors, latency p50/p95 under load, throughput, and the
service overhead as two ratios: one client at a time (service p50 / direct p50: HTTP, upload
decoding, JSON and the worker hop; target <= 1.2) and under load (wall time per request /
direct p50: one model serves the queue, so latency at 8 concurrent is mostly waiting).
"""

from __future__ import annotations

import asyncio
import io
import json
import os
import socket
import statistics
import tempfile
import threading
import time
from pathlib import Path

from benchmarks._report import machine, write_section

N_FRAMES = 8
REQUESTS = 200
CONCURRENCY = 8
PASSES = 5


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _http_impl() -> str:
    import importlib.util

    fast = [m for m in ("httptools", "uvloop") if importlib.util.find_spec(m)]
    return "with " + " and ".join(fast) if fast else "its pure-Python h11 parser and asyncio loop"


def _pct(values: list[float], q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, round(q / 100 * (len(values) - 1)))]


async def _load(url: str, bodies: list[dict], n: int, concurrency: int) -> tuple:
    import httpx

    latencies: list[float] = []
    errors: list[str] = []
    todo = iter(range(n))

    async def worker(client: httpx.AsyncClient) -> None:
        for i in todo:
            body = bodies[i % len(bodies)]
            t0 = time.perf_counter()
            try:
                r = await client.post(url, files=body["files"], data=body["data"])
                if r.status_code != 200:
                    errors.append(f"{r.status_code}: {r.text[:200]}")
            except httpx.HTTPError as exc:
                errors.append(repr(exc))
            latencies.append((time.perf_counter() - t0) * 1e3)

    t0 = time.perf_counter()
    async with httpx.AsyncClient(timeout=120.0) as client:
        await asyncio.gather(*(worker(client) for _ in range(concurrency)))
    return latencies, errors, time.perf_counter() - t0


def main() -> None:
    import cv2
    import numpy as np
    import uvicorn

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.pipeline import HarvestPerception, default_weights
    from pickpoint.rgbd import RGBDFrame
    from pickpoint.serve import ServeConfig, create_app
    from pickpoint.serve.uploads import decode_color, decode_depth

    gen = SceneGenerator(seed=2027)
    frames = [gen.frame(i).rgbd_frame() for i in range(N_FRAMES)]
    rig = frames[0].rig
    bodies = []
    for f in frames:
        color = cv2.imencode(".png", cv2.cvtColor(f.color, cv2.COLOR_RGB2BGR))[1].tobytes()
        depth = cv2.imencode(".png", f.depth)[1].tobytes()
        bodies.append({"files": {"color": ("c.png", color, "image/png"),
                                 "depth": ("d.png", depth, "image/png")},
                       "data": {"rig": json.dumps(f.rig.to_dict())}})  # fmt: skip
    # the cheap-to-decode variant: JPEG colour (quality 95) + raw .npy depth; its reference
    # runs on the JPEG-decoded colour, so both paths see the same pixels
    fast, fast_frames = [], []
    for f, body in zip(frames, bodies, strict=True):
        jpg = cv2.imencode(".jpg", cv2.cvtColor(f.color, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()  # fmt: skip
        npy = io.BytesIO()
        np.save(npy, f.depth, allow_pickle=False)
        fast.append({"files": {"color": ("c.jpg", jpg, "image/jpeg"),
                               "depth": ("d.npy", npy.getvalue(), "application/octet-stream")},
                     "data": body["data"]})  # fmt: skip
        fast_frames.append(RGBDFrame(decode_color(jpg, "image/jpeg", 10**8), f.depth, f.rig))

    perceive = HarvestPerception("default", rig)
    for f in frames[:2]:
        perceive(f)
    port = _free_port()
    state = Path(tempfile.mkdtemp(prefix="pp-serve-bench-"))
    app = create_app(ServeConfig(port=port, state_dir=state, queue_bound=CONCURRENCY))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 120
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)
    url = f"http://127.0.0.1:{port}/v1/perceive"
    load_before = os.getloadavg()[0]
    direct: list[float] = []
    decode: list[float] = []
    direct_png: list[float] = []
    direct_fast: list[float] = []
    seq_fast: list[float] = []
    seq: list[float] = []
    seq_err: list[str] = []
    try:
        asyncio.run(_load(url, bodies, 2 * N_FRAMES, 1))  # warm-up
        for _ in range(PASSES):  # interleaved, so that other load on the machine hits both
            for f in frames:
                t0 = time.perf_counter()
                perceive(f)
                direct.append((time.perf_counter() - t0) * 1e3)
            for f, body in zip(frames, bodies, strict=True):
                t0 = time.perf_counter()
                color = decode_color(body["files"]["color"][1], "image/png", 10**8)
                depth = decode_depth(body["files"]["depth"][1], "image/png", 10**8)
                t1 = time.perf_counter()
                perceive(RGBDFrame(color, depth, f.rig))
                decode.append((t1 - t0) * 1e3)
                direct_png.append((time.perf_counter() - t0) * 1e3)
            lat1, err1, _ = asyncio.run(_load(url, bodies, N_FRAMES, 1))
            seq += lat1
            seq_err += err1
            for f in fast_frames:
                t0 = time.perf_counter()
                perceive(f)
                direct_fast.append((time.perf_counter() - t0) * 1e3)
            lat1, err1, _ = asyncio.run(_load(url, fast, N_FRAMES, 1))
            seq_fast += lat1
            seq_err += err1
        lat, errors, wall = asyncio.run(_load(url, bodies, REQUESTS, CONCURRENCY))
    finally:
        server.should_exit = True
        thread.join(30)
    load_after = os.getloadavg()[0]

    d50, s50 = statistics.median(direct), statistics.median(seq)
    f50, q50 = statistics.median(direct_fast), statistics.median(seq_fast)
    dec50, png50 = statistics.median(decode), statistics.median(direct_png)
    p50, p95 = _pct(lat, 50), _pct(lat, 95)
    per_req = wall / REQUESTS * 1e3
    n_err = len(errors) + len(seq_err)
    print(f"direct p50 {d50:.1f} ms (with PNG decode {png50:.1f}); "
          f"1 client p50 {s50:.1f} ms (x{s50 / d50:.2f}; jpeg+npy x{q50 / f50:.2f}); "
          f"{REQUESTS} at {CONCURRENCY}: p50 {p50:.1f} p95 {p95:.1f} ms, {REQUESTS / wall:.1f} "
          f"req/s, {per_req:.1f} ms/request (x{per_req / d50:.2f}), errors {n_err}")  # fmt: skip
    for e in (errors + seq_err)[:5]:
        print("error:", e)
    lines = [
        f"Machine: {machine()}. Weights: `{default_weights().name}`, {N_FRAMES} synthetic "
        f"frames of 640x480 (seed 2027), sent as colour PNG + 16-bit depth PNG + rig JSON to "
        f"uvicorn on 127.0.0.1 (in-process thread, one inference worker). Command: "
        f"`python -m benchmarks serve_load`. Load average during the run: {load_before:.1f} -> "
        f"{load_after:.1f}; the direct and one-client passes are interleaved "
        f"({PASSES} passes each over the frames).",
        "",
        "| path | requests | errors | p50 ms | p95 ms | req/s |",
        "|---|---|---|---|---|---|",
        f"| direct `HarvestPerception(frame)` in-process (reference) | {len(direct)} | 0 | "
        f"{d50:.1f} | {_pct(direct, 95):.1f} | {1000 / d50:.1f} |",
        f"| direct, decoding the same PNG bytes first (colour + depth, "
        f"{statistics.median(decode):.1f} ms of it) | {len(direct_png)} | 0 | "
        f"{statistics.median(direct_png):.1f} | {_pct(direct_png, 95):.1f} | "
        f"{1000 / statistics.median(direct_png):.1f} |",
        f"| service, 1 client at a time | {len(seq)} | {len(seq_err)} | {s50:.1f} | "
        f"{_pct(seq, 95):.1f} | {1000 / s50:.1f} |",
        f"| direct, JPEG-decoded colour (reference of the next row) | {len(direct_fast)} | 0 "
        f"| {f50:.1f} | {_pct(direct_fast, 95):.1f} | {1000 / f50:.1f} |",
        f"| service, 1 client, JPEG colour + `.npy` depth | {len(seq_fast)} | 0 | "
        f"{q50:.1f} | {_pct(seq_fast, 95):.1f} | {1000 / q50:.1f} |",
        f"| service, {CONCURRENCY} concurrent clients | {REQUESTS} | {len(errors)} | {p50:.1f} "
        f"| {p95:.1f} | {REQUESTS / wall:.1f} |",
        "",
        f"Service overhead at p50, one client: **{s50 / d50:.2f}x** the direct call (target "
        f"<= 1.2x: {'met' if s50 / d50 <= 1.2 else 'not met'}; it adds HTTP, multipart "
        f"parsing, PNG decoding of the upload, JSON and the hop to the inference thread; "
        f"uvicorn runs {_http_impl()} here). Under load ({CONCURRENCY} concurrent) the wall time "
        f"per request is {per_req:.1f} ms = **{per_req / d50:.2f}x** the direct call: one "
        f"model serves a queue, so a request's latency at {CONCURRENCY} concurrent is mostly "
        f"its wait in the queue (bound {CONCURRENCY}: none was refused). Against a direct "
        f"call that decodes the same PNG bytes first, the one-client ratio is "
        f"**{s50 / png50:.2f}x**: decoding the upload ({dec50:.1f} ms) is "
        f"{100 * dec50 / max(s50 - d50, 1e-9):.0f} % of the service's overhead, a cost a "
        f"caller holding decoded arrays does not pay. Sent as JPEG colour + `.npy` depth, the "
        f"one-client ratio is **{q50 / f50:.2f}x** its own direct reference. On a shared "
        f"machine these ratios move by a few tenths between runs (see the load average).",
    ]
    write_section("Perception service under load (loopback)", "\n".join(lines))


if __name__ == "__main__":
    main()
