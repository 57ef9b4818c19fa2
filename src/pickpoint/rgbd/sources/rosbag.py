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
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass
from functools import partial
from io import BytesIO
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import CalibrationError, FileFormatError, PickpointError
from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.images import PNG_SIGNATURE, check_pixels
from pickpoint.rgbd.sources._bagio import Bag, BagDamagedError, open_bag
from pickpoint.rgbd.sources.base import SourceItem
from pickpoint.rgbd.transforms import check_rigid_transform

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

IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
#: ``sensor_msgs/Image`` colour encodings -> channels.
COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
#: ``sensor_msgs/Image`` depth encodings -> numpy dtype.
DEPTH_ENCODINGS = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
_TRANSPORTS = ("/compressed", "/compressedDepth", "/theora", "/zstd")
_SUPPORTED = (
    "colour: sensor_msgs/Image rgb8, bgr8, rgba8, bgra8, mono8 or CompressedImage jpeg/png; "
    "depth: Image 16UC1, mono16, 32FC1 or CompressedImage '16UC1; compressedDepth' / "
    "'32FC1; compressedDepth' (png)"
)
#: Runs of frames whose log times go back by more than this are read by a fresh stream.
_RUN_WINDOW_NS = 1_000_000_000
#: Pairing candidates kept per colour message (the nearest depth messages in the window).
_MAX_CANDIDATES = 8


# ---- decoding ------------------------------------------------------------------------------
def _short(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


def _pixels(msg: Any, channels: int, dtype: str, what: str) -> np.ndarray:
    """The (H, W[, C]) pixels of a ``sensor_msgs/Image``, honouring ``step`` and endianness."""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise FileFormatError(f"{what} is empty ({w}x{h})")
    check_pixels(f"{what} message", w, h, what)
    item = np.dtype(dtype).itemsize
    row = w * channels * item
    if step < row:
        raise FileFormatError(
            f"{what}: step {step} is less than width x bytes per pixel ({w} x "
            f"{channels * item} = {row})"
        )
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if data.size < step * h:
        raise FileFormatError(
            f"{what}: {data.size} bytes of pixel data, expected height x step = {h} x {step} "
            f"= {h * step}"
        )
    rows = np.ascontiguousarray(data[: step * h].reshape(h, step)[:, :row])
    order = ">" if msg.is_bigendian else "<"
    arr = rows.view(np.dtype(dtype).newbyteorder(order))
    arr = arr.reshape((h, w, channels) if channels > 1 else (h, w))
    return arr.astype(np.dtype(dtype), copy=False)  # native byte order; a copy when swapped


def _payload(msg: Any) -> bytes:
    return np.asarray(msg.data, dtype=np.uint8).tobytes()


def _payload_size(data: bytes, what: str) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header, before decoding."""
    from pickpoint.rgbd.images import _header_size

    if data[:8] == PNG_SIGNATURE and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    try:
        size = _header_size(BytesIO(data)) if data[:2] == b"\xff\xd8" else None
    except (struct.error, ValueError, IndexError):
        size = None
    if size is None:
        raise FileFormatError(f"{what}: the payload is neither a PNG nor a JPEG image")
    return size


def _imdecode(data: bytes, what: str) -> np.ndarray:
    w, h = _payload_size(data, what)
    check_pixels(f"{what} message", w, h, what)
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise FileFormatError(f"{what}: OpenCV cannot decode it ({exc})") from None
    if img is None or img.size == 0:
        raise FileFormatError(f"{what}: OpenCV cannot decode the compressed image")
    return img


def decode_color(msg: Any, msgtype: str = IMAGE) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a ``sensor_msgs/Image`` or ``CompressedImage`` message.

    Raises:
        FileFormatError: an encoding that is not colour or not supported, a bad ``step``,
            too little data, a payload OpenCV cannot decode, too many pixels.
    """
    what = "colour image"
    if msgtype == COMPRESSED:
        img = _imdecode(_payload(msg), what)
        if img.dtype != np.uint8:
            raise FileFormatError(
                f"{what}: compressed image is {img.dtype}, expected 8-bit colour (format "
                f"{msg.format!r})"
            )
        if img.ndim == 2:
            return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
        code = {3: cv2.COLOR_BGR2RGB, 4: cv2.COLOR_BGRA2RGB}.get(img.shape[2])
        if code is None:
            raise FileFormatError(f"{what}: compressed image has {img.shape[2]} channels")
        return cv2.cvtColor(img, code)
    enc = str(msg.encoding)
    if enc not in COLOR_ENCODINGS:
        raise FileFormatError(f"{what}: unsupported encoding {enc!r}; supported: {_SUPPORTED}")
    px = _pixels(msg, COLOR_ENCODINGS[enc], "u1", what)
    if enc == "rgb8":
        return px
    code = {
        "bgr8": cv2.COLOR_BGR2RGB,
        "rgba8": cv2.COLOR_RGBA2RGB,
        "bgra8": cv2.COLOR_BGRA2RGB,
        "mono8": cv2.COLOR_GRAY2RGB,
    }[enc]
    return cv2.cvtColor(px, code)


def _scale_raw(depth: np.ndarray, depth_scale: float, what: str) -> np.ndarray:
    """uint16 raw units -> uint16 millimetres (``depth_scale`` metres per unit)."""
    if depth_scale == 0.001:
        return depth
    mm = depth.astype(np.float64) * (depth_scale / 0.001)
    if mm.max(initial=0) > np.iinfo(np.uint16).max:
        raise FileFormatError(f"{what}: exceeds 65.535 m after scaling by {depth_scale}")
    return np.rint(mm).astype(np.uint16)


def _compressed_depth(msg: Any, what: str) -> np.ndarray:
    fmt = str(msg.format)
    data = _payload(msg)
    if data[:8] == PNG_SIGNATURE:
        header, png = None, data
    elif data[12:20] == PNG_SIGNATURE:
        header, png = data[:12], data[12:]
    else:
        raise FileFormatError(
            f"{what}: format {fmt!r} without a PNG payload; only the png variant of "
            "compressedDepth is supported (not rvl)"
        )
    img = _imdecode(png, what)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise FileFormatError(f"{what}: compressedDepth PNG is {img.dtype} {img.shape}, not 16-bit")
    enc = fmt.split(";")[0].strip()
    if enc in ("16UC1", "mono16"):
        return img
    if enc == "32FC1":
        if header is None:
            raise FileFormatError(f"{what}: 32FC1 compressedDepth without its 12-byte header")
        _, quant_a, quant_b = struct.unpack("<iff", header)
        inv = img.astype(np.float32)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth = np.float32(quant_a) / (inv - np.float32(quant_b))
        return np.where(img > 0, depth, np.float32(np.nan)).astype(np.float32)
    raise FileFormatError(f"{what}: compressedDepth of {enc!r}; supported: 16UC1, 32FC1")


def decode_depth(msg: Any, msgtype: str = IMAGE, depth_scale: float = 0.001) -> np.ndarray:
    """Depth of a ``sensor_msgs/Image`` or ``CompressedImage``: (H, W) uint16 millimetres
    (16-bit input, scaled by ``depth_scale`` metres per unit) or float32 metres (32FC1, NaN =
    no reading; :class:`~pickpoint.rgbd.RGBDFrame` converts it).

    Raises:
        FileFormatError: an encoding that is not depth or not supported, bad ``step``, too
            little data, an undecodable payload.
    """
    what = "depth image"
    if msgtype == COMPRESSED:
        fmt = str(msg.format)
        if "compresseddepth" in fmt.lower():
            depth = _compressed_depth(msg, what)
        else:
            depth = _imdecode(_payload(msg), what)
            if depth.dtype != np.uint16 or depth.ndim != 2:
                raise FileFormatError(
                    f"{what}: compressed image (format {fmt!r}) is {depth.dtype} "
                    f"{depth.shape}, expected 16-bit single-channel depth"
                )
    else:
        enc = str(msg.encoding)
        if enc not in DEPTH_ENCODINGS:
            raise FileFormatError(f"{what}: unsupported encoding {enc!r}; supported: {_SUPPORTED}")
        depth = _pixels(msg, 1, DEPTH_ENCODINGS[enc], what)
    if depth.dtype == np.uint16:
        return _scale_raw(depth, depth_scale, what)
    return depth


def image_role(msg: Any, msgtype: str) -> tuple[str, str]:
    """``(role, encoding)`` of an image message: role ``"color"``, ``"depth"`` or
    ``"unsupported"``; encoding the ``Image.encoding`` or ``CompressedImage.format``."""
    if msgtype == COMPRESSED:
        fmt = str(msg.format)
        low = fmt.lower()
        head = low.split(";")[0].strip()
        if "compresseddepth" in low or head in ("16uc1", "mono16", "32fc1"):
            return "depth", fmt
        if not low or any(k in low for k in ("jpeg", "jpg", "png")):
            return "color", fmt
        return "unsupported", fmt
    enc = str(msg.encoding)
    if enc in COLOR_ENCODINGS:
        return "color", enc
    if enc in DEPTH_ENCODINGS:
        return "depth", enc
    return "unsupported", enc


def _role(msg: Any, msgtype: str) -> tuple[str, str]:
    try:
        return image_role(msg, msgtype)
    except AttributeError:  # a message of a damaged type definition
        return "unsupported", "?"


# ---- header stamps and pairing -------------------------------------------------------------
def _header(raw: bytes, is2: bool) -> tuple[int, str]:
    """(stamp_ns, frame_id) of a serialised message that starts with ``std_msgs/Header``,
    read from the bytes without deserialising the image."""
    if is2:  # CDR: 4-byte encapsulation, int32 sec, uint32 nanosec, string (len incl. NUL)
        e = "<" if raw[1] & 1 else ">"
        sec, nsec, n = struct.unpack_from(e + "iII", raw, 4)
        frame = raw[16 : 16 + max(n - 1, 0)]
    else:  # ROS 1: uint32 seq, uint32 secs, uint32 nsecs, string (len, no NUL)
        _, sec, nsec, n = struct.unpack_from("<IIII", raw, 0)
        frame = raw[16 : 16 + n]
    if len(frame) != max(n - 1 if is2 else n, 0):
        raise ValueError("header cut short")
    return sec * 1_000_000_000 + nsec, frame.decode("utf-8")


def pair_stamps(
    color: np.ndarray | list[int], depth: np.ndarray | list[int], tolerance_ns: int
) -> dict[int, int]:
    """Pair colour and depth stamps: ``{colour index: depth index}``.

    Nearest neighbour within ``tolerance_ns``, each message used at most once; candidate pairs
    are taken closest first (ties: earlier colour, then earlier depth), so a depth message
    between two colour frames goes to the closer one.

    Example:
        >>> pair_stamps([0, 100, 200], [5, 190], 20)
        {0: 0, 2: 1}
    """
    c = np.asarray(color, dtype=np.int64)
    d = np.asarray(depth, dtype=np.int64)
    if not c.size or not d.size:
        return {}
    order = np.argsort(d, kind="stable")
    ds = d[order]
    lo = np.searchsorted(ds, c - tolerance_ns, "left")
    hi = np.searchsorted(ds, c + tolerance_ns, "right")
    cand: list[tuple[int, int, int]] = []
    for i in range(c.size):
        js = range(int(lo[i]), int(hi[i]))
        if len(js) > _MAX_CANDIDATES:
            js = sorted(js, key=lambda j, i=i: abs(int(c[i]) - int(ds[j])))[:_MAX_CANDIDATES]
        cand.extend((abs(int(c[i]) - int(ds[j])), i, int(order[j])) for j in js)
    cand.sort()
    pairs: dict[int, int] = {}
    used: set[int] = set()
    for _, i, j in cand:
        if i not in pairs and j not in used:
            pairs[i] = j
            used.add(j)
    return pairs


@dataclass(frozen=True)
class _Msg:
    """A colour or depth message found by the first pass."""

    key: tuple[int, int]  # (log time ns, index among messages of the topic at that log time)
    stamp: int
    frame: str


# ---- tf --------------------------------------------------------------------------------------
def _matrix(tf: Any) -> np.ndarray:
    """4x4 of a ``geometry_msgs/Transform`` (quaternion x, y, z, w; not renormalised, so that a
    bad quaternion fails the rigidity check instead of being silently fixed)."""
    t, q = tf.translation, tf.rotation
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = [float(t.x), float(t.y), float(t.z)]
    return T


def _chain(edges: dict[tuple[str, str], np.ndarray], to: str, frm: str) -> list | None:
    """Edges ``(parent, child, inverted)`` from ``to`` down to ``frm`` (breadth first), or
    None when the frames are not connected."""
    adj: dict[str, list[tuple[str, tuple[str, str], bool]]] = {}
    for p, c in edges:
        adj.setdefault(p, []).append((c, (p, c), False))
        adj.setdefault(c, []).append((p, (p, c), True))
    prev: dict[str, tuple[str, tuple[str, str], bool] | None] = {to: None}
    queue = deque([to])
    while queue:
        node = queue.popleft()
        if node == frm:
            path = []
            while prev[node] is not None:
                parent, edge, inv = prev[node]  # type: ignore[misc]
                path.append((edge, inv))
                node = parent
            return path[::-1]
        for nxt, edge, inv in adj.get(node, []):
            if nxt not in prev:
                prev[nxt] = (node, edge, inv)
                queue.append(nxt)
    return None


# ---- the source ------------------------------------------------------------------------------
def _base_topic(topic: str) -> str:
    for suffix in _TRANSPORTS:
        if topic.endswith(suffix):
            return topic[: -len(suffix)]
    return topic


def _sibling_info(topic: str) -> str:
    base = _base_topic(topic)
    return (base.rsplit("/", 1)[0] if "/" in base else "") + "/camera_info"


class RosbagSource:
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

    # ---- topics ------------------------------------------------------------------------------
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

    # ---- calibration -------------------------------------------------------------------------
    def _intrinsics(self, topic: str) -> Intrinsics | None:
        msg = self._deserialize(self._info_raw[topic], CAMERA_INFO)
        k = getattr(msg, "k", None)
        k = msg.K if k is None else k
        d = getattr(msg, "d", None)
        d = msg.D if d is None else d
        where = f"{self.path}: {topic}"
        if not np.any(np.asarray(k)):
            self.notes.append(f"{topic}: K is all zero (an uncalibrated camera): not used")
            return None
        bx, by = int(getattr(msg, "binning_x", 0)), int(getattr(msg, "binning_y", 0))
        roi = getattr(msg, "roi", None)
        if bx > 1 or by > 1 or (roi is not None and int(roi.width) and int(roi.height)):
            raise CalibrationError(
                f"{where}: CameraInfo with binning ({bx}, {by}) or a region of interest; "
                "pickpoint takes full-resolution intrinsics (give --rig)"
            )
        try:
            return Intrinsics.from_ros_camera_info(
                {
                    "k": [float(x) for x in k],
                    "d": [float(x) for x in d],
                    "width": int(msg.width),
                    "height": int(msg.height),
                }
            )
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    def _rig_from_bag(self) -> CameraRig | None:
        if self.info_topic is None or self.info_topic not in self._info_raw:
            infos = sorted(t for t, x in self._bag.topics.items() if x.msgtype == CAMERA_INFO)
            self.notes.append(
                f"no CameraInfo beside {self.color_topic}"
                + (
                    f" (CameraInfo topics: {', '.join(infos)}; pick one with --info-topic)"
                    if infos
                    else ""
                )
                + ": no rig from the recording"
            )
            return None
        color = self._intrinsics(self.info_topic)
        if color is None:
            return None
        first = self._first.get(self.color_topic)  # type: ignore[arg-type]
        if first is not None and self._bag.topics[self.color_topic].msgtype == IMAGE:  # type: ignore[index]
            size = (int(first.width), int(first.height))
            if size != color.size:
                raise CalibrationError(
                    f"{self.path}: {self.info_topic} is for {color.width}x{color.height} but "
                    f"{self.color_topic} images are {size[0]}x{size[1]}; give --info-topic or "
                    "--rig"
                )
        if self.depth_topic is None:
            return CameraRig.from_intrinsics(color)
        dinfo = self.depth_info_topic
        depth = self._intrinsics(dinfo) if dinfo and dinfo in self._info_raw else None
        if depth is None or depth == color:
            if depth is None:
                self.notes.append(
                    f"depth ({self.depth_topic}) taken as registered to colour (no CameraInfo "
                    "of its own)"
                )
            return CameraRig.from_intrinsics(color)
        T = np.eye(4)
        dframe = self._depth_frame()
        cframe = self.camera_frame
        chain = None
        if dframe and cframe and dframe != cframe:
            edges, _ = self._tf_edges()
            chain = _chain(edges, cframe, dframe)
            if chain is not None:
                T = self._compose(edges, chain)
        if chain is None:
            self.notes.append(
                f"depth has its own intrinsics ({dinfo}) but no tf from {dframe or '?'} to "
                f"{cframe or '?'}: identity extrinsic assumed"
            )
        return CameraRig(
            color,
            depth,
            check_rigid_transform(T, f"{self.path}: tf {cframe} <- {dframe} (T_color_depth)"),
        )

    def _depth_frame(self) -> str | None:
        return self._depth_msgs[0].frame.lstrip("/") if self._depth_msgs else None

    def _tf_edges(self) -> tuple[dict[tuple[str, str], np.ndarray], list[str]]:
        """``{(parent, child): T_parent_child}``: static transforms, and each moving one at the
        stamp nearest the first frame; plus the moving edges used."""
        at = self._plan[0][0].stamp if self._plan else 0
        static: dict[tuple[str, str], np.ndarray] = {}
        moving: dict[tuple[str, str], tuple[int, np.ndarray]] = {}
        for topic, raw in self._tf_raw:
            msg = self._deserialize(raw, self._bag.topics[topic].msgtype)
            for ts in msg.transforms:
                edge = (str(ts.header.frame_id).lstrip("/"), str(ts.child_frame_id).lstrip("/"))
                T = _matrix(ts.transform)
                if topic.rstrip("/").endswith("tf_static"):
                    static[edge] = T
                else:
                    st = ts.header.stamp
                    dt = abs(int(st.sec) * 1_000_000_000 + int(st.nanosec) - at)
                    if edge not in moving or dt < moving[edge][0]:
                        moving[edge] = (dt, T)
        edges = {**{e: T for e, (_, T) in moving.items()}, **static}
        return edges, [f"{p}->{c}" for p, c in moving if (p, c) not in static]

    @staticmethod
    def _compose(edges: dict[tuple[str, str], np.ndarray], chain: list) -> np.ndarray:
        T = np.eye(4)
        for edge, inv in chain:
            T = T @ (np.linalg.inv(edges[edge]) if inv else edges[edge])
        return T

    def _T_from_tf(self) -> np.ndarray:  # noqa: N802
        base, cam = self.base_frame, self.camera_frame
        if not self.tf_topics:
            raise CalibrationError(
                f"{self.path}: --base-frame {base} given but the recording has no /tf or "
                "/tf_static; give --hand-eye"
            )
        edges, moving = self._tf_edges()
        chain = _chain(edges, base, cam) if cam else None  # type: ignore[arg-type]
        if chain is None:
            frames = sorted({f for e in edges for f in e})
            raise CalibrationError(
                f"{self.path}: no tf chain from {base!r} to the camera frame {cam!r}; frames in "
                f"{', '.join(self.tf_topics)}: {', '.join(frames) or 'none'} (--camera-frame, "
                "--base-frame)"
            )
        used = [f"{p}->{c}" for (p, c), _ in chain if f"{p}->{c}" in moving]
        if used:
            self.notes.append(
                f"T_base_camera from /tf transforms that move ({', '.join(used)}), taken at the "
                "stamp nearest the first frame; later frames use the same transform"
            )
        T = self._compose(edges, chain)
        return check_rigid_transform(T, f"{self.path}: tf {base} <- {cam} (T_base_camera)")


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
