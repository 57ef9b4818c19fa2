"""``WS /v1/stream``: results pushed to every connected client, with back-pressure.

Seed 002 Fig. 3 streams detections from the Jetson to the PC and the cobot over TCP/IP; here
each processed frame (an upload to ``POST /v1/perceive``, or a frame of the replayed folder) is
published as one JSON message ``{"frame_id", "result", "tally", "dropped"}`` to every client.

Back-pressure: each client has a bounded buffer of ``stream_buffer`` messages. A client that
reads slower than frames arrive does not make the service grow memory: when its buffer is full
the *oldest* buffered message is dropped (the robot wants the newest frame), and ``dropped`` in
every message it then receives says how many it has lost so far.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from pathlib import Path
from typing import Any

__all__ = ["Hub", "Subscriber", "replay_folder"]

log = logging.getLogger("pickpoint.serve")


class Subscriber:
    """One client's bounded buffer (``size`` messages) and its drop count."""

    def __init__(self, size: int) -> None:
        self.buffer: deque[dict[str, Any]] = deque()
        self.size = size
        self.dropped = 0
        self._ready = asyncio.Event()

    def offer(self, message: dict[str, Any]) -> None:
        """Buffer ``message``, dropping the oldest one when the buffer is full (never blocks)."""
        if len(self.buffer) >= self.size:
            self.buffer.popleft()
            self.dropped += 1
        self.buffer.append(message)
        self._ready.set()

    async def next(self) -> dict[str, Any]:
        """The oldest buffered message with ``dropped`` so far (waits for one)."""
        while not self.buffer:
            self._ready.clear()
            await self._ready.wait()
        return {**self.buffer.popleft(), "dropped": self.dropped}


class Hub:
    """Fan-out of result messages to the connected clients (event-loop thread only)."""

    def __init__(self, buffer: int) -> None:
        self.buffer = buffer
        self.subscribers: set[Subscriber] = set()
        self.published = 0

    def subscribe(self) -> Subscriber:
        sub = Subscriber(self.buffer)
        self.subscribers.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)

    def publish(self, message: dict[str, Any]) -> None:
        """Offer ``message`` to every client (O(clients), never waits on a slow one)."""
        self.published += 1
        for sub in list(self.subscribers):
            sub.offer(message)


async def pump(websocket: Any, sub: Subscriber) -> None:
    """Send ``sub``'s messages until the client goes away; also notices a client that closes
    while no message is due."""

    async def sender() -> None:
        while True:
            await websocket.send_json(await sub.next())

    async def receiver() -> None:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return

    tasks = [asyncio.ensure_future(sender()), asyncio.ensure_future(receiver())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t


async def replay_folder(
    folder: Path, fps: float, process: Any, loop_forever: bool = True, rig: Any = None
) -> int:
    """Replay the frames of ``folder`` at ``fps`` frames/s through ``process(frame, frame_id)``
    (an async callable that runs perception and publishes); returns the frames processed.

    A frame that cannot be read is logged and skipped; a full inference queue skips the frame
    (the stream is live: it does not fall behind). Runs until cancelled when ``loop_forever``.
    """
    from pickpoint.errors import PickpointError
    from pickpoint.rgbd.sources import FolderSource
    from pickpoint.serve.engine import QueueFullError

    source = FolderSource(folder, rig=rig)
    items = list(source)
    if not items:
        log.warning("replay: no frames in %s", folder)
        return 0
    period = 1.0 / fps
    done = 0
    loop = asyncio.get_running_loop()
    while True:
        for item in items:
            t0 = loop.time()
            try:
                frame = await asyncio.to_thread(item.load)
                await process(frame, item.frame_id)
                done += 1
            except QueueFullError:
                log.debug("replay: queue full, frame %s skipped", item.frame_id)
            except PickpointError as exc:
                log.warning("replay: frame %s skipped: %s", item.frame_id, exc)
            await asyncio.sleep(max(0.0, period - (loop.time() - t0)))
        if not loop_forever:
            return done
