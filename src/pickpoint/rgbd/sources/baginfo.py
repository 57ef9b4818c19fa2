"""The topics of a recording: :func:`bag_info` / :func:`format_bag_info` (``pickpoint
bag-info``), and how :class:`~pickpoint.rgbd.sources.rosbag.RosbagSource` picks its colour,
depth and ``CameraInfo`` topics.

``_TopicChoice`` holds those methods of ``RosbagSource`` (a mixin: it uses the source's
``path``, ``notes``, ``_bag`` and ``_deserialize``): the one candidate there is for each role
(the raw topic when it and its ``/compressed`` transport are both there), the ``CameraInfo``
beside an image topic, and messages that list the image topics when a choice fails.
docs/robot-io.md describes the topics read.
"""

from __future__ import annotations

from contextlib import closing
from pathlib import Path
from typing import Any

from pickpoint.errors import FileFormatError
from pickpoint.rgbd.sources._bagio import Bag, BagDamagedError, open_bag
from pickpoint.rgbd.sources.bagcalib import CAMERA_INFO
from pickpoint.rgbd.sources.decode import _SUPPORTED, COMPRESSED, IMAGE, _role, image_role

__all__ = ["RATE_SAMPLE", "bag_info", "format_bag_info"]

_TRANSPORTS = ("/compressed", "/compressedDepth", "/theora", "/zstd")


def _short(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def _base_topic(topic: str) -> str:
    for suffix in _TRANSPORTS:
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _sibling_info(topic: str) -> str:
    base = _base_topic(topic)
    return (base.rsplit("/", 1)[0] if "/" in base else "") + "/camera_info"


class _TopicChoice:
    """Image and ``CameraInfo`` topic choice: methods of ``RosbagSource``."""

    def _image_topics_text(self) -> str:
        rows = [
            f"{t} ({_short(self._bag.topics[t].msgtype)}"
            + (f", {self._roles[t][1]}" if t in self._roles else "")
            + ")"
            for t in sorted(self._images)
        ]
        return ", ".join(rows) or "none"

    def _pick_topics(self, color_topic: str | None, depth_topic: str | None) -> None:
        bag = self._bag
        self._images = {t for t, top in bag.topics.items() if top.msgtype in (IMAGE, COMPRESSED)}
        if not self._images:
            listed = ", ".join(f"{t} ({_short(x.msgtype)})" for t, x in bag.topics.items())
            raise FileFormatError(
                f"{self.path}: no image topics (sensor_msgs/Image or CompressedImage); topics "
                f"there are: {listed or 'none'}"
            )
        self._roles: dict[str, tuple[str, str]] = {}
        for flag, topic in (("--color-topic", color_topic), ("--depth-topic", depth_topic)):
            if topic is not None and topic not in self._images:
                what = (
                    f"is a {_short(bag.topics[topic].msgtype)}, not an image"
                    if topic in bag.topics
                    else "is not in the recording"
                )
                first = self._probe({t for t in self._images if bag.topics[t].count})
                self._roles = {t: _role(m, bag.topics[t].msgtype) for t, m in first.items()}
                raise FileFormatError(
                    f"{self.path}: {flag} {topic} {what}; image topics there are: "
                    f"{self._image_topics_text()}"
                )
        if color_topic is not None and color_topic == depth_topic:
            raise FileFormatError(
                f"{self.path}: --color-topic and --depth-topic are both {color_topic}"
            )
        probe = (
            {color_topic, depth_topic} - {None}
            if color_topic is not None and depth_topic is not None
            else set(self._images)
        )
        self._first = self._probe({t for t in probe if t and bag.topics[t].count})
        self._roles = {t: _role(msg, bag.topics[t].msgtype) for t, msg in self._first.items()}
        self.color_topic = self._choose(color_topic, "color", "--color-topic")
        self.depth_topic = self._choose(depth_topic, "depth", "--depth-topic")
        if self.depth_topic is None:
            self.notes.append(
                f"{self.path} has no depth image topic: colour only (RGB models; an RGB-D "
                "model needs --depth-topic)"
            )

    def _probe(self, topics: set[str]) -> dict[str, Any]:
        """The first message of each of ``topics``, deserialised."""
        first: dict[str, Any] = {}
        if not topics:
            return first
        try:
            with closing(self._bag.messages(topics)) as stream:
                for topic, _, raw in stream:
                    if topic not in first:
                        first[topic] = self._deserialize(raw, self._bag.topics[topic].msgtype)
                        if len(first) == len(topics):
                            break
        except BagDamagedError:
            pass  # the first pass reports it
        return first

    def _choose(self, given: str | None, role: str, flag: str) -> str | None:
        name = "colour" if role == "color" else "depth"
        if given is not None:
            got = self._roles.get(given)
            if got is None:  # no messages on it
                raise FileFormatError(f"{self.path}: {flag} {given} has no messages")
            if got[0] != role:
                kind = "an unsupported" if got[0] == "unsupported" else f"a {got[0]}"
                raise FileFormatError(
                    f"{self.path}: {flag} {given} carries {kind} image ({got[1]!r}); "
                    f"supported: {_SUPPORTED}"
                )
            return given
        cands = sorted(t for t, (r, _) in self._roles.items() if r == role)
        if len(cands) == 2 and _base_topic(cands[1]) == cands[0]:
            self.notes.append(f"{name} from {cands[0]} (raw), not its transport {cands[1]}")
            cands = cands[:1]
        if len(cands) == 1:
            return cands[0]
        if not cands and role == "depth":
            return None
        if not cands:
            raise FileFormatError(
                f"{self.path}: no supported colour image topic; image topics there are: "
                f"{self._image_topics_text()}; supported: {_SUPPORTED}"
            )
        raise FileFormatError(
            f"{self.path}: several {name} topics ({', '.join(cands)}); pick one with {flag}"
        )

    def _pick_info(self, info_topic: str | None) -> str | None:
        topics = self._bag.topics
        infos = sorted(t for t, x in topics.items() if x.msgtype == CAMERA_INFO)
        if info_topic is not None:
            if info_topic not in topics or topics[info_topic].msgtype != CAMERA_INFO:
                raise FileFormatError(
                    f"{self.path}: --info-topic {info_topic} is not a CameraInfo topic of the "
                    f"recording; CameraInfo topics there are: {', '.join(infos) or 'none'}"
                )
            return info_topic
        sibling = _sibling_info(self.color_topic)  # type: ignore[arg-type]
        if sibling in infos and topics[sibling].count:
            return sibling
        return None

    def _depth_info(self) -> str | None:
        if self.depth_topic is None:
            return None
        sibling = _sibling_info(self.depth_topic)
        top = self._bag.topics.get(sibling)
        ok = top is not None and top.msgtype == CAMERA_INFO and top.count
        return sibling if ok and sibling != self.info_topic else None


# ---- topic discovery -------------------------------------------------------------------------
#: Messages per topic that ``bag_info`` reads to estimate a rate.
RATE_SAMPLE = 100


def bag_info(path: str | Path) -> list[dict[str, Any]]:
    """One dict per topic: ``topic``, ``msgtype``, ``count``, ``rate_hz`` (from the receive
    times of the first :data:`RATE_SAMPLE` messages; None with fewer than 2), and for image
    topics ``encoding`` (of the first message), ``size`` (``"WxH"``, raw images) and ``role``
    (``color``, ``depth`` or ``unsupported``).

    Raises:
        FileFormatError: not a readable recording.
    """
    return _bag_rows(open_bag(path))


def _bag_rows(bag: Bag) -> list[dict[str, Any]]:
    rows = []
    for name, top in sorted(bag.topics.items()):
        row: dict[str, Any] = {
            "topic": name,
            "msgtype": top.msgtype,
            "count": top.count,
            "rate_hz": None,
            "encoding": None,
            "size": None,
            "role": None,
        }
        times: list[int] = []
        first = None
        if top.count:
            try:
                with closing(bag.messages({name})) as stream:
                    for _, t, raw in stream:
                        times.append(t)
                        first = raw if first is None else first
                        if len(times) >= RATE_SAMPLE:
                            break
            except BagDamagedError:
                pass
        if len(times) >= 2 and times[-1] > times[0]:
            row["rate_hz"] = (len(times) - 1) / ((times[-1] - times[0]) / 1e9)
        if first is not None and top.msgtype in (IMAGE, COMPRESSED):
            try:
                msg = bag.deserialize(first, top.msgtype)
                row["role"], row["encoding"] = image_role(msg, top.msgtype)
                if top.msgtype == IMAGE:
                    row["size"] = f"{int(msg.width)}x{int(msg.height)}"
            except Exception:  # noqa: BLE001 - listed without details
                row["role"] = "unsupported"
        rows.append(row)
    return rows


def format_bag_info(path: str | Path) -> str:
    """The table ``pickpoint bag-info`` prints, with a suggested ``detect`` line."""
    bag = open_bag(path)
    rows = _bag_rows(bag)
    lines = [f"{bag.path}: {bag.kind}, {len(rows)} topic(s)"]
    if bag.recovered:
        lines.append(f"note: read by scanning its records ({bag.recovered})")
    table = [("topic", "type", "count", "Hz", "encoding", "size", "role")]
    for r in rows:
        hz = f"{r['rate_hz']:.1f}" if r["rate_hz"] else "-"
        table.append((r["topic"], _short(r["msgtype"]), str(r["count"]), hz,
                      r["encoding"] or "-", r["size"] or "-", r["role"] or ""))  # fmt: skip
    widths = [max(len(row[k]) for row in table) for k in range(7)]
    for n, row in enumerate(table):
        cells = [
            c.rjust(w) if k in (2, 3, 5) else c.ljust(w)  # numbers and sizes to the right
            for k, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
        if n == 0:
            lines.append("-" * len(lines[-1]))
    color = [r["topic"] for r in rows if r["role"] == "color"]
    depth = [r["topic"] for r in rows if r["role"] == "depth"]
    if color:
        cmd = f"pickpoint detect {bag.path} --color-topic {color[0]}"
        if depth:
            cmd += f" --depth-topic {depth[0]}"
        lines += [
            "",
            f"colour topics: {', '.join(color)}",
            f"depth topics: {', '.join(depth) or 'none'}",
            f"e.g. {cmd} --out runs/x",
        ]
    else:
        lines += ["", "no supported colour image topic"]
    return "\n".join(lines)
