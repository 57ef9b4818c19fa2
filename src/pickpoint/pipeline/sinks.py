"""Extra per-frame sinks of ``pickpoint detect``: a ROS 2 recording and a Rerun log.

``detect --write-bag OUT.mcap`` writes the input frames and every result as ROS 2 messages
(:class:`pickpoint.pipeline.ros.ResultBagWriter`, docs/ros2-messages.md); ``--view OUT.rrd``
logs them for the Rerun viewer (:class:`pickpoint.pipeline.view.RerunLogger`, needs the
optional ``rerun-sdk``). Both are opened before the first frame - an existing bag path or a
missing ``rerun-sdk`` is a one-line error before any work - and closed on every exit (Ctrl-C
included), so the files are always valid. A sink that fails on one frame fails that frame only
(``run_detect``'s ``on_frame`` contract).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["detect_sinks"]

OnFrame = Callable[[Any, Any, Any], None]


@contextlib.contextmanager
def detect_sinks(
    source: Any,
    T_base_camera: np.ndarray | None,
    write_bag: str | Path | None = None,
    view: str | Path | None = None,
    camera_frame: str | None = None,
    base_frame: str | None = None,
) -> Iterator[OnFrame | None]:
    """Open the requested sinks for ``source``; yields ``on_frame(item, frame, result)`` or
    ``None`` when none is requested.

    Args:
        source: the opened :class:`~pickpoint.rgbd.sources.FrameSource` (its rig and camera
            frame go into the recording).
        T_base_camera: the hand-eye the run uses (written to ``/tf_static``).
        write_bag: ROS 2 recording path (``.mcap``: one file; else a rosbag2 folder).
        view: Rerun ``.rrd`` path.
        camera_frame, base_frame: TF frame names (defaults: the recording's colour
            ``frame_id`` or ``camera_color_optical_frame``; ``base_link``).
    """
    with contextlib.ExitStack() as stack:
        sinks: list[OnFrame] = []
        if write_bag:
            from pickpoint.pipeline.ros import ResultBagWriter

            bag = stack.enter_context(
                ResultBagWriter(
                    write_bag,
                    camera_frame=camera_frame
                    or getattr(source, "camera_frame", None)
                    or "camera_color_optical_frame",
                    base_frame=base_frame or "base_link",
                    T_base_camera=T_base_camera,
                    rig=source.rig,
                )
            )
            sinks.append(lambda item, frame, res: bag.write(frame, res, item.stamp_ns))
        if view:
            from pickpoint.pipeline.view import RerunLogger

            viewer = stack.enter_context(RerunLogger(view, rig=source.rig))
            sinks.append(lambda item, frame, res: viewer.log(frame, res, item.stamp_ns))

        def on_frame(item: Any, frame: Any, result: Any) -> None:
            for sink in sinks:
                sink(item, frame, result)

        yield on_frame if sinks else None
