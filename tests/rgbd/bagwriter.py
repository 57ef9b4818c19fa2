"""Write ROS 1 / ROS 2 (sqlite3, mcap) recordings of synthetic frames with ``rosbags``, for the
frame-source tests: every image encoding pickpoint reads, CameraInfo and tf."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

COLOR_TOPIC = "/camera/color/image_raw"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
INFO_TOPIC = "/camera/color/camera_info"
DEPTH_INFO_TOPIC = "/camera/aligned_depth_to_color/camera_info"
COLOR_FRAME = "camera_color_optical_frame"
#: compressed_depth_image_transport's defaults (depth_max 10 m, depth_quantization 100)
QUANT_A = 100.0 * 101.0
QUANT_B = 1.0 - QUANT_A / 10.0

_TF_MSG = "geometry_msgs/TransformStamped[] transforms\n"


def typestore(kind: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if kind == "ros1":
        store = get_typestore(Stores.ROS1_NOETIC)
        store.register(get_types_from_msg(_TF_MSG, "tf2_msgs/msg/TFMessage"))
        return store
    return get_typestore(Stores.ROS2_HUMBLE)


@dataclass
class Tf:
    parent: str
    child: str
    T: np.ndarray
    static: bool = True
    stamp_ns: int = 0


@dataclass
class Recording:
    """What to write; ``colors``/``depths`` are lists of arrays (RGB uint8, uint16 mm or
    float32 m) with their header stamps; ``None`` in a list drops that message."""

    colors: list[Any]
    color_stamps: list[int]
    depths: list[Any] = field(default_factory=list)
    depth_stamps: list[int] = field(default_factory=list)
    color_encoding: str = "rgb8"  # rgb8 bgr8 rgba8 bgra8 mono8 jpeg png, or any string
    depth_encoding: str = "16UC1"  # 16UC1 32FC1 mono16 cd16 cd32 (compressedDepth), png16
    info: Any = None  # Intrinsics of the colour camera
    depth_info: Any = None
    tfs: list[Tf] = field(default_factory=list)
    pad: int = 0  # bytes of row padding (step > width * bpp)
    bigendian: bool = False
    color_topic: str = COLOR_TOPIC
    depth_topic: str = DEPTH_TOPIC
    info_topic: str = INFO_TOPIC
    depth_info_topic: str = DEPTH_INFO_TOPIC
    frame_id: str = COLOR_FRAME
    depth_frame_id: str | None = None
    log_times: list[int] | None = None  # receive times of the colour messages (default: stamps)
    depth_log_times: list[int] | None = None  # receive times of the depth messages
    color_encodings: list[str] | None = None  # per-frame colour encodings (default: all one)
    extra_images: dict[str, str] = field(default_factory=dict)  # topic -> colour encoding


def _header(store: Any, stamp: int, frame: str, seq: int = 0) -> Any:
    H = store.types["std_msgs/msg/Header"]
    T = store.types["builtin_interfaces/msg/Time"]
    kw: dict[str, Any] = {"stamp": T(sec=stamp // 10**9, nanosec=stamp % 10**9), "frame_id": frame}
    if "seq" in H.__dataclass_fields__:
        kw["seq"] = seq
    return H(**kw)


def _raw_image(store, header, arr, encoding, pad=0, bigendian=False):
    Image = store.types["sensor_msgs/msg/Image"]
    arr = np.asarray(arr)
    h, w = arr.shape[:2]
    if bigendian and arr.dtype.itemsize > 1:
        arr = arr.astype(arr.dtype.newbyteorder(">"))
    rows = arr.reshape(h, -1).view(np.uint8).reshape(h, -1)
    if pad:
        rows = np.hstack([rows, np.full((h, pad), 0xAB, np.uint8)])
    return Image(header=header, height=h, width=w, encoding=encoding,
                 is_bigendian=int(bigendian), step=rows.shape[1],
                 data=np.ascontiguousarray(rows).reshape(-1))  # fmt: skip


def _compressed(store, header, data: bytes, fmt: str):
    C = store.types["sensor_msgs/msg/CompressedImage"]
    return C(header=header, format=fmt, data=np.frombuffer(data, np.uint8).copy())


def color_message(store, header, rgb, encoding, pad=0):
    """A colour message of ``rgb`` in ``encoding`` (``jpeg``/``png``: CompressedImage)."""
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 90])
        return _compressed(store, header, buf.tobytes(), "rgb8; jpeg compressed bgr8")
    if encoding == "png":
        ok, buf = cv2.imencode(".png", bgr)
        return _compressed(store, header, buf.tobytes(), "bgr8; png compressed bgr8")
    conv = {
        "rgb8": rgb,
        "bgr8": bgr,
        "rgba8": cv2.cvtColor(rgb, cv2.COLOR_RGB2RGBA),
        "bgra8": cv2.cvtColor(rgb, cv2.COLOR_RGB2BGRA),
        "mono8": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY),
    }.get(encoding, rgb)
    return _raw_image(store, header, conv, encoding, pad)


def depth_message(store, header, depth, encoding, pad=0, bigendian=False):
    if encoding in ("16UC1", "mono16"):
        return _raw_image(store, header, depth.astype(np.uint16), encoding, pad, bigendian)
    if encoding == "32FC1":
        return _raw_image(store, header, depth.astype(np.float32), encoding, pad, bigendian)
    if encoding == "cd16":
        ok, buf = cv2.imencode(".png", depth.astype(np.uint16))
        head = struct.pack("<iff", 0, 0.0, 0.0)
        return _compressed(store, header, head + buf.tobytes(), "16UC1; compressedDepth png")
    if encoding == "cd32":
        inv = cd32_quantize(depth)
        ok, buf = cv2.imencode(".png", inv)
        head = struct.pack("<iff", 0, QUANT_A, QUANT_B)
        return _compressed(store, header, head + buf.tobytes(), "32FC1; compressedDepth png")
    if encoding == "png16":
        ok, buf = cv2.imencode(".png", depth.astype(np.uint16))
        return _compressed(store, header, buf.tobytes(), "16UC1; png compressed 16UC1")
    return _raw_image(store, header, depth, encoding, pad, bigendian)


def cd32_quantize(depth_m: np.ndarray) -> np.ndarray:
    """compressed_depth_image_transport's inverse-depth quantisation of 32FC1 depth."""
    d = depth_m.astype(np.float32)
    ok = np.isfinite(d) & (d > 0)
    inv = np.zeros(d.shape, np.uint16)
    inv[ok] = (np.float32(QUANT_A) / d[ok] + np.float32(QUANT_B)).astype(np.uint16)
    return inv


def cd32_expected(depth_m: np.ndarray) -> np.ndarray:
    """Metres the reader should give back for ``depth_m`` written as cd32."""
    inv = cd32_quantize(depth_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.float32(QUANT_A) / (inv.astype(np.float32) - np.float32(QUANT_B))
    return np.where(inv > 0, out, np.float32(np.nan)).astype(np.float32)


def camera_info(store, header, intr):
    CI = store.types["sensor_msgs/msg/CameraInfo"]
    ROI = store.types["sensor_msgs/msg/RegionOfInterest"]
    fields = CI.__dataclass_fields__
    up = "K" in fields
    k = np.array(intr.K, dtype=np.float64).reshape(-1)
    p = np.zeros(12)
    p[[0, 2, 5, 6, 10]] = [intr.fx, intr.cx, intr.fy, intr.cy, 1.0]
    kw = {
        "header": header,
        "height": intr.height,
        "width": intr.width,
        "distortion_model": "plumb_bob",
        ("D" if up else "d"): np.array(intr.distortion, dtype=np.float64),
        ("K" if up else "k"): k,
        ("R" if up else "r"): np.eye(3).reshape(-1),
        ("P" if up else "p"): p,
        "binning_x": 0,
        "binning_y": 0,
        "roi": ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    }
    return CI(**kw)


def quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    return tuple(float(v) for v in Rotation.from_matrix(R).as_quat())


def tf_message(store, tfs: list[Tf]):
    TS = store.types["geometry_msgs/msg/TransformStamped"]
    Tr = store.types["geometry_msgs/msg/Transform"]
    V = store.types["geometry_msgs/msg/Vector3"]
    Q = store.types["geometry_msgs/msg/Quaternion"]
    M = store.types["tf2_msgs/msg/TFMessage"]
    out = []
    for tf in tfs:
        x, y, z, w = quaternion(tf.T[:3, :3])
        t = tf.T[:3, 3]
        out.append(
            TS(header=_header(store, tf.stamp_ns, tf.parent), child_frame_id=tf.child,
               transform=Tr(translation=V(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                            rotation=Q(x=x, y=y, z=z, w=w)))
        )  # fmt: skip
    return M(transforms=out)


def write(path: Path, rec: Recording, kind: str = "mcap", compression: str = "") -> Path:
    """Write ``rec`` as ``kind``: ``ros1`` (``path`` a .bag), ``sqlite3`` or ``mcap`` (``path``
    a ROS 2 bag folder); ``compression``: ``lz4``/``bz2`` chunks (ros1), ``zstd`` chunks
    (mcap); returns ``path``."""
    store = typestore(kind)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        writer.chunk_threshold = 256 * 1024  # several chunks, as a real recording has
        if compression:
            writer.set_compression(Writer.CompressionFormat[compression.upper()])
        ser = store.serialize_ros1
    else:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=9, storage_plugin=plugin)
        if compression:
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        ser = store.serialize_cdr
    msgs: list[tuple[int, str, Any, str]] = []  # (log time, topic, msg, type)
    img_t = "sensor_msgs/msg/Image"
    comp_t = "sensor_msgs/msg/CompressedImage"
    ctype = comp_t if rec.color_encoding in ("jpeg", "png") else img_t
    dtype = comp_t if rec.depth_encoding in ("cd16", "cd32", "png16") else img_t
    log_times = rec.log_times or rec.color_stamps
    for i, (arr, st) in enumerate(zip(rec.colors, rec.color_stamps, strict=True)):
        if arr is None:
            continue
        h = _header(store, st, rec.frame_id, i)
        enc = rec.color_encodings[i] if rec.color_encodings else rec.color_encoding
        msgs.append((log_times[i], rec.color_topic,
                     color_message(store, h, arr, enc, rec.pad), ctype))  # fmt: skip
        if rec.info is not None:
            msgs.append((log_times[i], rec.info_topic, camera_info(store, h, rec.info),
                         "sensor_msgs/msg/CameraInfo"))  # fmt: skip
        for topic, enc in rec.extra_images.items():
            t = comp_t if enc in ("jpeg", "png") else img_t
            msgs.append((log_times[i], topic, color_message(store, h, arr, enc), t))
    dframe = rec.depth_frame_id or rec.frame_id
    dlog = rec.depth_log_times or rec.depth_stamps
    for i, (arr, st) in enumerate(zip(rec.depths, rec.depth_stamps, strict=True)):
        if arr is None:
            continue
        h = _header(store, st, dframe, i)
        msg = depth_message(store, h, arr, rec.depth_encoding, rec.pad, rec.bigendian)
        msgs.append((dlog[i], rec.depth_topic, msg, dtype))
        if rec.depth_info is not None:
            msgs.append((dlog[i], rec.depth_info_topic, camera_info(store, h, rec.depth_info),
                         "sensor_msgs/msg/CameraInfo"))  # fmt: skip
    static = [tf for tf in rec.tfs if tf.static]
    t0 = min(m[0] for m in msgs) if msgs else 0
    if static:
        msgs.append((t0, "/tf_static", tf_message(store, static), "tf2_msgs/msg/TFMessage"))
    for tf in rec.tfs:
        if not tf.static:
            msgs.append((tf.stamp_ns, "/tf", tf_message(store, [tf]), "tf2_msgs/msg/TFMessage"))
    msgs.sort(key=lambda m: m[0])
    with writer:
        conns: dict[str, Any] = {}
        for _, topic, _, msgtype in msgs:
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
        for t, topic, msg, msgtype in msgs:
            writer.write(conns[topic], t, ser(msg, msgtype))
    return path


def storage_file(bag: Path) -> Path:
    """The .mcap/.db3 inside a ROS 2 bag folder."""
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


def truncate(path: Path, fraction: float) -> None:
    size = path.stat().st_size
    with path.open("r+b") as fh:
        fh.truncate(int(size * fraction))
