"""Network input encodings of RGB-D frames, named by the model that takes them.

An :class:`Encoding` turns an :class:`~pickpoint.rgbd.RGBDFrame` into the (H, W, C) uint8 array
*in network order*: exactly what ``cv2.imread`` of the dataset image gives back
(``IMREAD_COLOR`` for 3 channels, ``IMREAD_UNCHANGED`` for 4, the flags Ultralytics' dataloader
uses), and so what Ultralytics' dataloader and ``predict`` receive. The synth writer writes
``encode(frame)`` through :func:`write_encoded_image`; the pipeline passes ``encode(frame)`` to
``predict``; the two tensors are equal for every encoding (``tests/pipeline/test_parity.py``).

Registered encodings, channel order as it lies in the array (index 0 first):

``rgb`` (3 channels): **B, G, R**.
    The colour image as OpenCV holds it. Ultralytics reverses 3-channel arrays to R, G, B itself
    (dataloader and predictor alike). Written as a plain 3-channel PNG. The RGB rows of seed 000
    Table 1, seed 001 (YOLO-TMPPD) and seed 003 (YOLO-SCM).
``bgrd`` (4 channels): **B, G, R, D**.
    Seed 000 §2.2.1's single-stream RGB-D fusion: colour plus the 8-bit depth code of
    :func:`~pickpoint.rgbd.encode_depth` (``[near, far]`` -> 1..255, 0 = no reading or out of
    range). Identical to ``to_network_order(fuse_rgbd(frame))``; the file is a marked RGBA PNG
    (R, G, B, A = depth code) so viewers show the colour (docs/decisions.md, "4-channel order").
    StarBL-YOLO and the seed 000 RGB-D ablation models.
``ctd`` (4 channels): **L, a, b, N**.
    Seed 002 §2.2.5 (1), :func:`~pickpoint.rgbd.ctd_input`: Lab in OpenCV's 8-bit scaling
    (L * 255 / 100, a + 128, b + 128) and N = the normal-angle code (seed 002 Eq. 9, our reading:
    ``1 + round(254 * theta / 90 deg)``, 0 = no normal) inside the Lab/depth ROI mask
    (§2.2.2, with ``[near, far]`` as the depth window), 0 outside. Needs colour intrinsics
    (``frame.rig``) for the normals. The file is a marked 4-channel PNG whose R, G, B, A samples
    hold b, a, L, N (cv2 writes its arrays as BGRA). YOLOv7-tiny-CTD.

Each encoding is a pure function of the frame and the depth range: same frame, same bytes. More
encodings are added with :func:`register_encoding` (a test module may register its own).

Files (:mod:`pickpoint.rgbd.encoded_files`, re-exported here): 3-channel encodings are plain
PNGs; 4-channel ones are PNGs with pickpoint's marker (:mod:`pickpoint.rgbd.encode`) whose JSON
carries ``"encoding": name``, so that :func:`read_encoded_image` refuses an image of another
encoding and names both. A marker without ``encoding`` (written before the field existed) is
``bgrd``.

Models name their encoding with the YAML key ``input_encoding`` (:func:`encoding_of_cfg`); the
YAML travels inside every checkpoint (``model.yaml``), so :func:`encoding_of_model` reads it
back. Configs and checkpoints from before the key fall back to ``input_order`` (``BGR`` ->
``rgb``, ``BGRD`` -> ``bgrd``), then to their channel count (3 -> ``rgb``, 4 -> ``bgrd``).

Example:
    >>> import numpy as np
    >>> from pickpoint.rgbd import RGBDFrame
    >>> f = RGBDFrame(np.zeros((4, 6, 3), np.uint8), np.full((4, 6), 500, np.uint16))
    >>> enc = get_encoding("bgrd")
    >>> x = enc.encode(f, 300.0, 1000.0)
    >>> x.shape, x.dtype.name, enc.order_text
    ((4, 6, 4), 'uint8', 'B,G,R,D')
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.rgbd.ctd import ctd_input
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM, _check_range, encode_depth
from pickpoint.rgbd.frame import RGBDFrame

__all__ = [
    "Encoding",
    "encode_bgrd",
    "encode_ctd",
    "encode_rgb",
    "encoding_names",
    "encoding_of_cfg",
    "encoding_of_model",
    "get_encoding",
    "image_encoding",
    "read_encoded_image",
    "register_encoding",
    "write_encoded_image",
]

EncodeFn = Callable[[RGBDFrame, float, float], np.ndarray]
_NAME = re.compile(r"^[a-z][a-z0-9_-]*$")


@dataclass(frozen=True, repr=False)
class Encoding:
    """A named network input encoding of an RGB-D frame.

    Attributes:
        name: registry key, lower case (``"bgrd"``); the YAML's ``input_encoding``.
        channels: C of the array, 3 or 4 (a PNG holds at most 4 samples per pixel; Ultralytics
            reads 3-channel images as colour and 4-channel ones unchanged).
        order: the C channel names in array order (network order), e.g. ``("B", "G", "R", "D")``.
        summary: one line: what the channels hold and which seed section defines them.
        encode: ``encode(frame, near_mm, far_mm) -> (H, W, C) uint8`` in network order; a pure
            function (no state, same input -> same bytes).
        needs_intrinsics: ``encode`` needs ``frame.rig`` (camera intrinsics); without it it
            raises :class:`~pickpoint.errors.CalibrationError`.
        encode_color_only: ``(H, W, 3) uint8 RGB -> (H, W, C) uint8``: the array for a colour
            image with no depth reading at all (depth-derived channels 0). An
            :class:`RGBDFrame` cannot hold such depth; the synth writer needs it for scenes with
            nothing in sensor range. ``None``: the encoding cannot encode such an image.
        depth_code: what the 4th channel's values mean; recorded in the PNG marker.
    """

    name: str
    channels: int
    order: tuple[str, ...]
    summary: str
    encode: EncodeFn
    needs_intrinsics: bool = False
    encode_color_only: Callable[[np.ndarray], np.ndarray] | None = None
    depth_code: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ConfigError(
                f"encoding name must be lower-case letters, digits, '-' or '_' (starting with a "
                f"letter), got {self.name!r}"
            )
        if isinstance(self.channels, bool) or self.channels not in (3, 4):
            raise ConfigError(
                f"encoding {self.name!r}: channels must be 3 or 4 (a PNG holds at most 4 samples "
                f"per pixel), got {self.channels!r}"
            )
        order = tuple(self.order)
        if len(order) != self.channels or not all(isinstance(c, str) and c for c in order):
            raise ConfigError(
                f"encoding {self.name!r}: order must name its {self.channels} channels, "
                f"got {self.order!r}"
            )
        object.__setattr__(self, "order", order)
        if not callable(self.encode):
            raise ConfigError(f"encoding {self.name!r}: encode must be callable")

    @property
    def order_text(self) -> str:
        """The channel order as text, ``"B,G,R,D"``."""
        return ",".join(self.order)

    @property
    def input_order(self) -> str:
        """The YAML's ``input_order`` of this encoding: ``"BGR"``, ``"BGRD"``, ``"LabN"``."""
        return "".join(self.order)

    @property
    def file_channels(self) -> str:
        """What a PNG's samples hold, in file order (cv2 stores arrays as BGR(A), so channels 0
        and 2 swap): ``"R,G,B,D"`` for ``bgrd``, ``"b,a,L,N"`` for ``ctd``."""
        o = self.order
        return ",".join((o[2], o[1], o[0], *o[3:]))

    def __repr__(self) -> str:
        return f"Encoding({self.name!r}, {self.channels} channels {self.order_text})"

    def describe(self) -> str:
        """``'bgrd' (B,G,R,D)``: the name with the order, for messages."""
        return f"{self.name!r} ({self.order_text})"


# ---- the built-in encodings -------------------------------------------------------------------


def encode_rgb(frame: RGBDFrame, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """``rgb``: (H, W, 3) uint8 **B, G, R** (depth unused; Ultralytics reverses to R, G, B)."""
    _check_range(near_mm, far_mm)
    return cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR)


def _rgb_color_only(color: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(color, cv2.COLOR_RGB2BGR)


def encode_bgrd(frame: RGBDFrame, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """``bgrd`` (seed 000 §2.2.1): (H, W, 4) uint8 **B, G, R, D**, D = :func:`encode_depth`.

    The frame is registered to the colour camera first when its rig says so. Equal to
    ``to_network_order(fuse_rgbd(frame, near_mm, far_mm))``.
    """
    frame = frame.registered()
    x = cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGRA)
    x[..., 3] = encode_depth(frame.depth, near_mm, far_mm)
    return x


def _bgrd_color_only(color: np.ndarray) -> np.ndarray:
    x = cv2.cvtColor(color, cv2.COLOR_RGB2BGRA)
    x[..., 3] = 0
    return x


def encode_ctd(frame: RGBDFrame, near_mm: float = NEAR_MM, far_mm: float = FAR_MM) -> np.ndarray:
    """``ctd`` (seed 002 §2.2.5 (1)): (H, W, 4) uint8 **L, a, b, N** (:func:`ctd_input`).

    ``near_mm``/``far_mm`` are the ROI's depth window (seed 002 §2.2.2). Raises
    :class:`CalibrationError` when the frame has no rig (the normals need intrinsics).
    """
    if frame.rig is None:
        raise CalibrationError(
            f"encoding 'ctd' (seed 002 §2.2.5 (1)) needs camera intrinsics for its normal-angle "
            f"channel, but frame {frame.frame_id or '<unnamed>'} has no CameraRig: give the frame "
            "a rig (CLI: --rig rig.yaml)"
        )
    return ctd_input(frame, near_mm=near_mm, far_mm=far_mm)


def _ctd_color_only(color: np.ndarray) -> np.ndarray:
    lab = cv2.cvtColor(color, cv2.COLOR_RGB2Lab)
    return np.concatenate([lab, np.zeros_like(lab[..., :1])], axis=2)


RGB = Encoding(
    "rgb",
    3,
    ("B", "G", "R"),
    "colour as OpenCV holds it (Ultralytics reverses 3-channel input to R, G, B)",
    encode_rgb,
    needs_intrinsics=False,
    encode_color_only=_rgb_color_only,
)
BGRD = Encoding(
    "bgrd",
    4,
    ("B", "G", "R", "D"),
    "seed 000 §2.2.1: colour + 8-bit depth code (near..far -> 1..255, 0 = none)",
    encode_bgrd,
    needs_intrinsics=False,
    encode_color_only=_bgrd_color_only,
    depth_code="linear 1..255, 0 = none",
)
CTD = Encoding(
    "ctd",
    4,
    ("L", "a", "b", "N"),
    "seed 002 §2.2.5 (1): Lab + normal-angle code inside the Lab/depth ROI, 0 outside",
    encode_ctd,
    needs_intrinsics=True,
    encode_color_only=_ctd_color_only,
    depth_code="N: normal angle to the optical axis, 1 + round(254 * theta / 90 deg) inside "
    "the Lab/depth ROI; 0 = no normal or outside",
)

_REGISTRY: dict[str, Encoding] = {e.name: e for e in (RGB, BGRD, CTD)}
#: The encoding a model or data set of 3 / 4 channels has when it names none (before the key).
_BY_CHANNELS = {3: "rgb", 4: "bgrd"}


def register_encoding(encoding: Encoding, *, replace: bool = False) -> Encoding:
    """Add ``encoding`` to the registry; returns it.

    A second encoding under a taken name is refused unless ``replace=True`` (re-registering
    the same object is a no-op).
    """
    if not isinstance(encoding, Encoding):
        raise ConfigError(f"register_encoding needs an Encoding, got {type(encoding).__name__}")
    have = _REGISTRY.get(encoding.name)
    if have is not None and have is not encoding and not replace:
        raise ConfigError(
            f"input encoding {encoding.name!r} is already registered ({have.order_text}); "
            "choose another name or pass replace=True"
        )
    _REGISTRY[encoding.name] = encoding
    return encoding


def encoding_names() -> list[str]:
    """Names of the registered encodings, in registration order."""
    return list(_REGISTRY)


def get_encoding(name: str | Encoding) -> Encoding:
    """The registered encoding ``name`` (an :class:`Encoding` is returned as is).

    Raises:
        ConfigError: unknown name; the message lists the known ones.
    """
    if isinstance(name, Encoding):
        return name
    key = name.strip().lower() if isinstance(name, str) else None
    if key not in _REGISTRY:
        raise ConfigError(
            f"unknown input encoding {name!r}; known encodings: {', '.join(_REGISTRY)}"
        )
    return _REGISTRY[key]


def encoding_of_cfg(cfg: Mapping[str, Any], where: str | None = None) -> Encoding:
    """The encoding a model config (YAML dict, a checkpoint's ``model.yaml``) declares.

    Reads ``input_encoding``; without it (configs and checkpoints from before the key) the
    ``input_order`` (``BGR`` -> ``rgb``, ``BGRD`` -> ``bgrd``, any registered encoding's
    :attr:`Encoding.input_order`), and without that the ``channels`` (3, the Ultralytics
    default, -> ``rgb``; 4 -> ``bgrd``).

    Raises:
        ConfigError: an unknown name or order, or a value of the wrong type; ``where`` (a file
            or model name) prefixes the message.
    """
    at = f"{where}: " if where else ""
    if not isinstance(cfg, Mapping):
        raise ConfigError(f"{at}a model config must be a mapping, got {type(cfg).__name__}")
    name = cfg.get("input_encoding")
    if name is not None:
        if not isinstance(name, str):
            raise ConfigError(f"{at}field 'input_encoding' must be a string, got {name!r}")
        try:
            return get_encoding(name)
        except ConfigError as exc:
            raise ConfigError(f"{at}field 'input_encoding': {exc}") from None
    order = cfg.get("input_order")
    if order is not None:
        for enc in _REGISTRY.values():
            if str(order).upper() == enc.input_order.upper():
                return enc
        known = ", ".join(f"{e.input_order} ({e.name})" for e in _REGISTRY.values())
        raise ConfigError(
            f"{at}field 'input_order' {order!r} names no registered input encoding; known "
            f"orders: {known}. Set 'input_encoding' to one of: {', '.join(_REGISTRY)}"
        )
    channels = cfg.get("channels", 3)
    if channels in _BY_CHANNELS and not isinstance(channels, bool):
        return _REGISTRY[_BY_CHANNELS[int(channels)]]
    raise ConfigError(
        f"{at}the config names no 'input_encoding' and its channels ({channels!r}) are neither "
        f"3 (rgb) nor 4 (bgrd); set 'input_encoding' to one of: {', '.join(_REGISTRY)}"
    )


def _first_conv_channels(net: Any) -> int | None:
    modules = getattr(net, "modules", None)
    if not callable(modules):
        return None
    for m in modules():
        c = getattr(m, "in_channels", None)
        if isinstance(c, int) and hasattr(m, "weight"):
            return c
    return None


def encoding_of_model(model: Any) -> Encoding:
    """The encoding a model takes: an ``ultralytics.YOLO`` / ``PickpointYOLO``, its
    ``nn.Module`` (``DetectionModel``, ``PoseModel``), an ``AutoBackend`` around one, or a
    config dict.

    Reads the model's ``yaml`` (which a checkpoint carries) with :func:`encoding_of_cfg`, whose
    fallbacks cover checkpoints from before ``input_encoding``; a model without a YAML falls
    back to the input channels of its first convolution (3 -> ``rgb``, 4 -> ``bgrd``).

    Raises:
        ConfigError: unknown encoding, or the declared encoding's channel count differs from the
            network's first convolution (e.g. a stock ``YOLO(yaml)`` that built 3 channels).
    """
    if isinstance(model, Mapping):
        return encoding_of_cfg(model)
    node, yaml, net = model, None, None
    for _ in range(4):  # YOLO -> nn.Module (-> AutoBackend -> nn.Module)
        if node is None:
            break
        y = getattr(node, "yaml", None)
        if isinstance(y, dict):
            yaml, net = y, node
            break
        node = getattr(node, "model", None)
    if net is None:
        net = getattr(model, "model", model)
    have = _first_conv_channels(net)
    label = str(getattr(model, "model_name", "") or (yaml or {}).get("yaml_file", "") or "model")
    if yaml is not None:
        enc = encoding_of_cfg(yaml, where=label)
    elif have in _BY_CHANNELS:
        enc = _REGISTRY[_BY_CHANNELS[have]]
    else:
        raise ConfigError(
            f"{label}: cannot tell the model's input encoding (no YAML config, first "
            f"convolution takes {have} channels)"
        )
    if have is not None and have != enc.channels:
        raise ConfigError(
            f"{label}: the config declares input encoding {enc.describe()}, {enc.channels} "
            f"channels, but the network's first convolution takes {have}; build it with "
            "pickpoint.models.create() (stock YOLO(yaml) always builds 3 channels)"
        )
    return enc


# ---- files: in pickpoint.rgbd.encoded_files (which needs the registry above), re-exported -----

from pickpoint.rgbd.encoded_files import _check_array as _check_array  # noqa: E402
from pickpoint.rgbd.encoded_files import (  # noqa: E402
    image_encoding,
    read_encoded_image,
    write_encoded_image,
)
