"""Frames from ROS 1 bags, ROS 2 bags (sqlite3, mcap) and MCAP files, through ``rosbags``.

What is read (docs/robot-io.md has the full table):

* colour: ``sensor_msgs/Image`` (rgb8, bgr8, rgba8, bgra8, mono8) and ``CompressedImage``
  (jpeg/png, decoded by OpenCV); depth: ``Image`` 16UC1/mono16 (raw units, millimetres unless
  the rig's ``depth_scale`` says otherwise) and 32FC1 (metres, NaN = no reading), and
  ``CompressedImage`` ``16UC1; compressedDepth`` / ``32FC1; compressedDepth`` (PNG payload);
  row padding (``step``) and ``is_bigendian`` are honoured;
* colour and depth paired by header stamp: nearest neighbour within the tolerance, each message
  used once, closest pairs first; the unpaired ones counted; frames in stamp order;
* ``CameraInfo`` beside the colour topic (or ``info_topic``) -> the rig: ``K`` as the
  intrinsics (images assumed rectified), depth registered to colour unless the depth topic has
  its own ``CameraInfo`` with other intrinsics (then both, with ``T_color_depth`` from tf, or
  identity when tf has no chain between the two frames - said in :attr:`RosbagSource.notes`);
* ``/tf`` and ``/tf_static`` -> ``T_base_camera`` when ``base_frame`` is given and connected to
  the colour images' frame (static transforms as they are; a moving one at the stamp nearest the
  first frame, said in the notes), validated by
  :func:`~pickpoint.rgbd.transforms.check_rigid_transform`.

Reading is two passes: the first reads the message headers only (stamps, frame ids; no image
is decoded) to pair and order the frames; the second streams the paired messages, and each
:class:`~pickpoint.rgbd.sources.base.SourceItem` decodes its pair on ``load()``. A recording
that cannot be read to its end (truncated, damaged, never closed by its recorder) gives the
frames before the damage, then raises :class:`~pickpoint.rgbd.sources._bagio.BagDamagedError`.

Where the parts live: image decoding in :mod:`~pickpoint.rgbd.sources.decode`; stamps and
pairing in :mod:`~pickpoint.rgbd.sources.pairing`; topic choice, :func:`bag_info` and
:func:`format_bag_info` in :mod:`~pickpoint.rgbd.sources.baginfo`; ``CameraInfo`` and tf in
:mod:`~pickpoint.rgbd.sources.bagcalib`; raw message access and the recovery of damaged files
in :mod:`~pickpoint.rgbd.sources._bagio`. This module: :class:`RosbagSource`, the two passes.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from contextlib import closing
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError, FileFormatError, PickpointError
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.sources._bagio import Bag, BagDamagedError, open_bag
from pickpoint.rgbd.sources.bagcalib import CAMERA_INFO as CAMERA_INFO
from pickpoint.rgbd.sources.bagcalib import TF_TYPES, _BagCalibration
from pickpoint.rgbd.sources.baginfo import RATE_SAMPLE as RATE_SAMPLE
from pickpoint.rgbd.sources.baginfo import _short, _TopicChoice, bag_info, format_bag_info
from pickpoint.rgbd.sources.base import SourceItem
from pickpoint.rgbd.sources.decode import (
    COLOR_ENCODINGS,
    DEPTH_ENCODINGS,
    decode_color,
    decode_depth,
    image_role,
)
from pickpoint.rgbd.sources.decode import COMPRESSED as COMPRESSED
from pickpoint.rgbd.sources.decode import IMAGE as IMAGE
from pickpoint.rgbd.sources.pairing import _header, _Msg, pair_stamps

__all__ = [
    "COLOR_ENCODINGS",
    "DEPTH_ENCODINGS",
    "RosbagSource",
    "bag_info",
    "decode_color",
    "decode_depth",
    "format_bag_info",
    "image_role",
    "pair_stamps",
]

#: Runs of frames whose log times go back by more than this are read by a fresh stream.
_RUN_WINDOW_NS = 1_000_000_000


class RosbagSource(_TopicChoice, _BagCalibration):
    """Colour(/depth) frames of a ROS recording; see the module docstring.

    Args:
        path: ``.bag``, ``.mcap``, ``.db3`` or a ROS 2 bag folder.
        color_topic, depth_topic: image topics; None picks the one candidate there is (the
            raw topic when it and its ``/compressed`` transport are both there). No depth
            candidate gives a colour-only source.
        info_topic: ``CameraInfo`` of the colour camera (default: ``camera_info`` beside the
            colour topic).
        base_frame: tf frame of the robot base; gives :attr:`T_base_camera`.
        camera_frame: tf frame of the camera (default: the colour images' ``frame_id``).
        tolerance_ms: pairing tolerance on header stamps.
        rig: replaces the rig from ``CameraInfo`` (a :class:`CameraRig` or a rig file).

    Attributes:
        stats: ``color``, ``depth`` (messages read), ``frames``, ``paired``,
            ``unpaired_color``, ``unpaired_depth``, ``stamps_backwards`` (messages whose stamp
            is earlier than the one before on the same topic), ``unreadable`` (headers that
            could not be read), ``damaged`` (1 when the file cannot be read to its end).
        notes: one-line remarks on what was assumed (depth registered, tf nearest the first
            frame, a recovered file, ...).

    Raises:
        FileFormatError: no image topics, a topic that is not there (the message lists the image
            topics), several candidates and none chosen, an unsupported encoding on the first
            message, an unreadable file.
    """

    def __init__(
        self,
        path: str | Path,
        color_topic: str | None = None,
        depth_topic: str | None = None,
        info_topic: str | None = None,
        base_frame: str | None = None,
        camera_frame: str | None = None,
        tolerance_ms: float = 20.0,
        rig: CameraRig | str | Path | None = None,
    ) -> None:
        self.path = Path(path)
        self.notes: list[str] = []
        self._bag: Bag = open_bag(self.path)
        bag = self._bag
        if bag.recovered:
            self.notes.append(f"{self.path} was read by scanning its records ({bag.recovered})")
        from pickpoint.rgbd.sources.base import _check_tolerance

        self._tol_ns = int(round(_check_tolerance(tolerance_ms) * 1e6))
        self._pick_topics(color_topic, depth_topic)
        self.info_topic = self._pick_info(info_topic)
        self.depth_info_topic = self._depth_info()
        self.tf_topics = sorted(
            t for t, top in bag.topics.items() if top.msgtype in TF_TYPES and top.count
        )
        self.base_frame = base_frame.lstrip("/") if base_frame else None
        self._camera_frame = camera_frame.lstrip("/") if camera_frame else None
        self._index()
        self._rig_error: CalibrationError | None = None
        self._rig: CameraRig | None = None
        if isinstance(rig, CameraRig):
            self._rig = rig
        elif rig is not None:
            self._rig = CameraRig.load(rig)
        else:
            try:
                self._rig = self._calibration(self._rig_from_bag, "CameraInfo")
            except CalibrationError as exc:
                self._rig_error = exc
        self._T: np.ndarray | None = None
        self._T_error: CalibrationError | None = None
        if self.base_frame is not None:
            try:
                self._T = self._calibration(self._T_from_tf, "tf")
            except CalibrationError as exc:
                self._T_error = exc

    def _calibration(self, read: Any, what: str) -> Any:
        """``read()``, with a message that does not have the fields it should (a damaged
        recording) as a :class:`CalibrationError`."""
        try:
            return read()
        except (AttributeError, TypeError, ValueError, FileFormatError) as exc:
            if isinstance(exc, CalibrationError):
                raise
            detail = " ".join(str(exc).split())
            raise CalibrationError(
                f"{self.path}: malformed {what} message ({type(exc).__name__}: {detail})"
            ) from None

    # ---- public state ----------------------------------------------------------------------
    @property
    def rig(self) -> CameraRig | None:
        """Rig given, else from ``CameraInfo``; raises the ``CalibrationError`` of a bad one."""
        if self._rig_error is not None:
            raise self._rig_error
        return self._rig

    @property
    def T_base_camera(self) -> np.ndarray | None:  # noqa: N802 - the package's transform name
        """From ``/tf``/``/tf_static`` when ``base_frame`` was given, else None; raises the
        ``CalibrationError`` of a chain that is missing or not rigid."""
        if self._T_error is not None:
            raise self._T_error
        return None if self._T is None else self._T.copy()

    @property
    def camera_frame(self) -> str | None:
        """tf frame of the camera: the one given, else the colour images' ``frame_id``."""
        if self._camera_frame:
            return self._camera_frame
        return self._color[0].frame.lstrip("/") if self._color else None

    def __len__(self) -> int:
        return len(self._plan)

    def close(self) -> None:
        """Close the recording's files (garbage collection does it too)."""
        self._bag.close()

    def __enter__(self) -> RosbagSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[SourceItem]:
        topics = {t for t in (self.color_topic, self.depth_topic) if t}
        for run in self._runs():
            needed: set[tuple[str, tuple[int, int]]] = set()
            for i in run:
                c, d = self._plan[i]
                needed.add((self.color_topic, c.key))
                if d is not None:
                    needed.add((self.depth_topic, d.key))  # type: ignore[arg-type]
            start = min(key[0] for _, key in needed)
            buf: dict[tuple[str, tuple[int, int]], bytes] = {}
            seen: dict[tuple[str, int], int] = {}
            with closing(self._bag.messages(topics, start=start)) as stream:
                for i in run:
                    c, d = self._plan[i]
                    want = [(self.color_topic, c.key)]
                    if d is not None:
                        want.append((self.depth_topic, d.key))  # type: ignore[arg-type]
                    while any(w not in buf for w in want):
                        try:
                            topic, t, raw = next(stream)
                        except StopIteration:
                            raise FileFormatError(
                                f"{self.path}: frame {i} was not found on the second read "
                                "(did the file change while it was read?)"
                            ) from None
                        k = seen.get((topic, t), 0)
                        seen[(topic, t)] = k + 1
                        if (topic, (t, k)) in needed:
                            buf[(topic, (t, k))] = raw
                    raws = [buf.pop(w) for w in want]
                    yield self._item(i, c, raws[0], raws[1] if d is not None else None)
        if self._damage is not None:
            raise self._damage

    # topics: baginfo._TopicChoice; CameraInfo and tf: bagcalib._BagCalibration

    # ---- first pass: headers, pairing --------------------------------------------------------
    def _index(self) -> None:
        bag = self._bag
        streams = {t: [] for t in (self.color_topic, self.depth_topic) if t}
        infos = {t for t in (self.info_topic, self.depth_info_topic) if t}
        self._info_raw: dict[str, bytes] = {}
        self._tf_raw: list[tuple[str, bytes]] = []
        keep_tf = bool(self.tf_topics) and (
            self.base_frame is not None or self.depth_info_topic is not None
        )
        want = set(streams) | infos | (set(self.tf_topics) if keep_tf else set())
        seen: dict[tuple[str, int], int] = {}
        unreadable = 0
        self._damage: BagDamagedError | None = None
        try:
            for topic, t, raw in bag.messages(want):
                if topic in streams:
                    k = seen.get((topic, t), 0)
                    seen[(topic, t)] = k + 1
                    try:
                        stamp, frame = _header(raw, bag.is2)
                    except (struct.error, ValueError, IndexError):
                        unreadable += 1
                        continue
                    streams[topic].append(_Msg((t, k), stamp, frame))
                elif topic in infos:
                    self._info_raw.setdefault(topic, raw)
                else:
                    self._tf_raw.append((topic, raw))
        except BagDamagedError as exc:
            self._damage = exc
        backwards = 0
        for topic, msgs in streams.items():
            if msgs and not any(m.stamp for m in msgs):
                self.notes.append(
                    f"{topic} has no header stamps (all 0): paired and ordered by the "
                    "recording's receive time instead"
                )
                streams[topic] = msgs = [_Msg(m.key, m.key[0], m.frame) for m in msgs]
            backwards += sum(b.stamp < a.stamp for a, b in zip(msgs, msgs[1:], strict=False))
        if backwards:
            self.notes.append(
                f"header stamps go backwards {backwards} time(s) (a clock jump or reset?): "
                "frames are paired and ordered by stamp"
            )
        self._color = streams[self.color_topic]  # type: ignore[index]
        depth = streams.get(self.depth_topic) if self.depth_topic else None
        self._depth_msgs = depth or []
        plan: list[tuple[_Msg, _Msg | None]]
        if depth is None:
            plan = [(c, None) for c in self._color]
            paired = 0
        else:
            pairs = pair_stamps(
                [m.stamp for m in self._color], [m.stamp for m in depth], self._tol_ns
            )
            plan = [(self._color[i], depth[j]) for i, j in pairs.items()]
            paired = len(plan)
        plan.sort(key=lambda p: (p[0].stamp, p[0].key))
        self._plan = plan
        n_depth = len(depth) if depth is not None else 0
        self.stats = {
            "color": len(self._color),
            "depth": n_depth,
            "frames": len(plan),
            "paired": paired,
            "unpaired_color": len(self._color) - paired if depth is not None else 0,
            "unpaired_depth": n_depth - paired,
            "stamps_backwards": backwards,
            "unreadable": unreadable,
            "damaged": int(self._damage is not None),
        }
        if depth is not None and (self.stats["unpaired_color"] or self.stats["unpaired_depth"]):
            self.notes.append(
                f"{paired} colour/depth pairs within {self._tol_ns / 1e6:g} ms; unpaired: "
                f"{self.stats['unpaired_color']} colour, {self.stats['unpaired_depth']} depth"
            )
        if self._damage is not None:
            self.notes.append(
                f"{self.path} cannot be read to its end: the {len(plan)} frame(s) before the "
                "damage are read, then the source stops with an error"
            )
        if not plan and self._damage is None:
            raise FileFormatError(
                f"{self.path}: no frames: {len(self._color)} colour and {n_depth} depth "
                f"message(s), none paired within {self._tol_ns / 1e6:g} ms"
            )

    def _runs(self) -> list[list[int]]:
        """Plan indices in runs that one forward stream can serve (a clock jump starts one)."""
        runs: list[list[int]] = []
        frontier = 0
        for i, (c, d) in enumerate(self._plan):
            times = [c.key[0]] + ([d.key[0]] if d is not None else [])
            if not runs or min(times) < frontier - _RUN_WINDOW_NS:
                runs.append([])
                frontier = max(times)
            runs[-1].append(i)
            frontier = max(frontier, *times)
        return runs

    # ---- items -------------------------------------------------------------------------------
    def _deserialize(self, raw: bytes, msgtype: str) -> Any:
        try:
            return self._bag.deserialize(raw, msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags' serde errors are of many kinds
            raise FileFormatError(
                f"cannot deserialise the {_short(msgtype)} message ({type(exc).__name__}: {exc})"
            ) from None

    def _item(self, i: int, c: _Msg, craw: bytes, draw: bytes | None) -> SourceItem:
        hint = None if draw is not None else "the recording has no depth topic (--depth-topic)"
        return SourceItem(
            f"f{i:06d}_{c.stamp}",
            f"{self.path}:{self.color_topic}@{c.stamp}",
            c.stamp,
            partial(self._load, craw, draw, f"f{i:06d}_{c.stamp}"),
            hint,
        )

    def _load(self, craw: bytes, draw: bytes | None, frame_id: str) -> Any:
        try:
            return self._decode(craw, draw, frame_id)
        except (AttributeError, TypeError, ValueError) as exc:
            if isinstance(exc, PickpointError):
                raise
            raise FileFormatError(
                f"malformed image message ({type(exc).__name__}: {exc})"
            ) from None

    def _decode(self, craw: bytes, draw: bytes | None, frame_id: str) -> Any:
        from pickpoint.rgbd.frame import RGBDFrame

        ctype = self._bag.topics[self.color_topic].msgtype  # type: ignore[index]
        color = decode_color(self._deserialize(craw, ctype), ctype)
        if draw is None:
            return color
        dtype = self._bag.topics[self.depth_topic].msgtype  # type: ignore[index]
        rig = self.rig
        depth = decode_depth(
            self._deserialize(draw, dtype), dtype, rig.depth_scale if rig else 0.001
        )
        return RGBDFrame(color, depth, rig, frame_id)
