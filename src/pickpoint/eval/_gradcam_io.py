"""Plumbing of :mod:`pickpoint.eval.gradcam`: network input, letterbox geometry, head output.

Everything here mirrors what Ultralytics' ``predict`` does to a frame, so that the detections
Grad-CAM explains are the ones ``model.predict`` reports (``tests/eval/test_gradcam.py`` checks
the two against each other):

* :func:`network_input`: a frame -> the (H, W, C) uint8 array in network order, as
  :class:`~pickpoint.pipeline.HarvestPerception` builds it (:mod:`pickpoint.rgbd.encodings`);
* :func:`letterbox` + :func:`to_tensor`: Ultralytics' ``LetterBox`` (``auto=True``, the
  predictor's minimum rectangle) and its preprocessing (3-channel arrays reversed to R, G, B,
  more channels kept, / 255);
* :class:`Letterbox`: where the image lies in the padded input, both ways (boxes and maps);
* :func:`parse_head_output`: the eval-mode return of a YOLOv8-style ``Detect``/``Pose`` head.
  Ultralytics 8.4 returns ``(decoded, raw)`` with ``raw`` a dict (``boxes``, ``scores``: class
  logits, ``feats``, ``kpts``: raw keypoints); earlier 8.x releases returned ``(decoded, maps)``
  (per-level maps) or, for ``Pose``, ``(decoded, (maps, kpts))``. All three are read; anything
  else (an end-to-end head that decodes and filters inside, a new layout) is refused loudly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import ConfigError, ShapeError

__all__ = [
    "HeadOutput",
    "Letterbox",
    "display_rgb",
    "letterbox",
    "net_of",
    "network_input",
    "parse_head_output",
    "resolve_layers",
    "to_tensor",
]


def network_input(
    frame: Any, encoding: Any, near_mm: float, far_mm: float, encoded: bool = False
) -> np.ndarray:
    """The (H, W, C) uint8 network-order array of ``frame`` for a model of ``encoding``.

    ``frame``: an :class:`~pickpoint.rgbd.RGBDFrame` (encoded with ``encoding``), an (H, W, 3)
    RGB image (``rgb`` models), an (H, W, 4) R, G, B, D image (``rgb``/``bgrd`` models: D is
    the 8-bit depth code), or, with ``encoded=True``, the network-order array itself (what
    ``Encoding.encode`` / ``read_encoded_image`` return), taken as is.

    Raises:
        ShapeError: not a uint8 (H, W, 3|4) array, the wrong channel count, or an array for an
            encoding that needs colour and depth separately (``ctd``: pass an RGBDFrame).
    """
    from pickpoint.rgbd.encode import to_network_order
    from pickpoint.rgbd.frame import RGBDFrame

    if isinstance(frame, RGBDFrame):
        return encoding.encode(frame.registered(), near_mm, far_mm)
    arr = np.asarray(frame)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.dtype != np.uint8:
        raise ShapeError(
            f"image must be an RGBDFrame or an (H, W, 3|4) uint8 array, got {arr.shape} {arr.dtype}"
        )
    if encoded:
        if arr.shape[2] != encoding.channels:
            raise ShapeError(
                f"encoded input has {arr.shape[2]} channels, the model's encoding "
                f"{encoding.describe()} has {encoding.channels}"
            )
        return np.ascontiguousarray(arr)
    if encoding.name not in ("rgb", "bgrd"):
        raise ShapeError(
            f"the model takes the {encoding.describe()} encoding, built from colour "
            "and depth: pass an RGBDFrame (with a rig), or the encoded array with "
            "encoded=True"
        )
    if encoding.channels == 4 and arr.shape[2] == 3:
        raise ShapeError(
            "the model takes RGB-D input (4 channels) but the image has no depth: "
            "pass an RGBDFrame, an (H, W, 4) R, G, B, D array, or (CLI) --depth"
        )
    if encoding.channels == 3:
        return np.ascontiguousarray(arr[..., 2::-1])  # R, G, B(, D) -> B, G, R
    return to_network_order(arr)


def display_rgb(x: np.ndarray, encoding: Any) -> np.ndarray:
    """(H, W, 3) uint8 RGB to draw on, from a network-order array: B, G, R reversed; ``ctd``'s
    L, a, b converted back to RGB (the N channel is not shown)."""
    if encoding.order[:3] == ("L", "a", "b"):
        return cv2.cvtColor(np.ascontiguousarray(x[..., :3]), cv2.COLOR_Lab2RGB)
    return np.ascontiguousarray(x[..., 2::-1])


@dataclass(frozen=True)
class Letterbox:
    """Where an (h0, w0) image lies inside the letterboxed (h1, w1) network input.

    ``gain`` (input px per image px) and ``pad`` (left, top) follow Ultralytics' ``scale_boxes``,
    so boxes mapped back with :meth:`to_image` equal ``predict``'s.
    """

    image_hw: tuple[int, int]
    input_hw: tuple[int, int]

    @property
    def gain(self) -> float:
        (h0, w0), (h1, w1) = self.image_hw, self.input_hw
        return min(h1 / h0, w1 / w0)

    @property
    def pad(self) -> tuple[int, int]:
        (h0, w0), (h1, w1) = self.image_hw, self.input_hw
        g = self.gain
        return round((w1 - w0 * g) / 2 - 0.1), round((h1 - h0 * g) / 2 - 0.1)

    def to_input(self, xyxy: np.ndarray) -> np.ndarray:
        """(..., 4) image-pixel boxes -> input pixels."""
        px, py = self.pad
        return np.asarray(xyxy, np.float64) * self.gain + np.array([px, py, px, py])

    def to_image(self, xyxy: np.ndarray) -> np.ndarray:
        """(..., 4) input-pixel boxes -> image pixels, clipped to the image (``scale_boxes``)."""
        px, py = self.pad
        b = (np.asarray(xyxy, np.float64) - np.array([px, py, px, py])) / self.gain
        h0, w0 = self.image_hw
        return np.clip(b, 0, [w0, h0, w0, h0])

    def points_to_image(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) input-pixel points -> image pixels, clipped (``scale_coords``)."""
        px, py = self.pad
        p = (np.asarray(xy, np.float64) - np.array([px, py])) / self.gain
        h0, w0 = self.image_hw
        return np.clip(p, 0, [w0, h0])

    def map_to_image(self, cam: np.ndarray) -> np.ndarray:
        """(h1, w1) map over the input -> (h0, w0) over the image: the padding cropped off, the
        rest resized bilinearly."""
        (h0, w0), g = self.image_hw, self.gain
        px, py = self.pad
        uw, uh = max(round(w0 * g), 1), max(round(h0 * g), 1)
        inner = np.ascontiguousarray(cam[py : py + uh, px : px + uw], np.float32)
        return cv2.resize(inner, (w0, h0), interpolation=cv2.INTER_LINEAR)


def letterbox(x: np.ndarray, imgsz: int, stride: int) -> tuple[np.ndarray, Letterbox]:
    """Ultralytics' predictor letterbox of ``x`` (auto: padded to the minimum multiple of
    ``stride``): the (h1, w1, C) array and its :class:`Letterbox`."""
    from ultralytics.data.augment import LetterBox

    out = LetterBox(int(imgsz), auto=True, stride=int(stride))(image=x)
    if out.ndim == 2:  # cv2 drops a trailing channel axis of 1
        out = out[..., None]
    return out, Letterbox(tuple(x.shape[:2]), tuple(out.shape[:2]))


def to_tensor(img: np.ndarray, device: Any, dtype: Any) -> Any:
    """(h, w, C) uint8 -> (1, C, h, w) in [0, 1], 3-channel input reversed to R, G, B (as
    Ultralytics' predictor does; 4-channel input stays in network order)."""
    import torch

    t = torch.from_numpy(np.ascontiguousarray(img)).to(device).permute(2, 0, 1)[None]
    if t.shape[1] == 3:
        t = t.flip(1)
    return t.to(dtype) / 255.0


@dataclass
class HeadOutput:
    """One image's head output, anchors last (A = sum over levels of h * w).

    Attributes:
        decoded: (4 + nc + nk, A) boxes xywh in input pixels, class probabilities, keypoints
            (x, y[, visibility probability]) in input pixels; differentiable.
        cls_logits: (nc, A) class logits (before the sigmoid), or None when the head gives
            no raw output (then the targets use the probabilities in ``decoded``).
        kpt_raw: (nk, A) raw keypoints (visibility logits at rows ``3k + 2``), or None.
        nc, nk: classes and keypoint values per anchor (nk = K * ndim, 0 for ``Detect``).
    """

    decoded: Any
    cls_logits: Any
    kpt_raw: Any
    nc: int
    nk: int


def _cat_levels(maps: Any) -> Any:
    import torch

    return torch.cat([m.reshape(m.shape[0], m.shape[1], -1) for m in maps], 2)


def parse_head_output(out: Any, head: Any) -> HeadOutput:
    """Read the eval-mode output of ``head`` (see the module docstring for the layouts).

    Raises:
        ConfigError: an end-to-end head, or an output layout this module does not know.
    """
    import torch

    name = type(head).__name__
    if getattr(head, "end2end", False) or getattr(head, "one2one_cv2", None) is not None:
        raise ConfigError(
            f"explain needs a YOLOv8-style Detect/Pose head; this model's {name} "
            "head is end-to-end (it filters its anchors inside)"
        )
    nc = int(head.nc)
    nk = int(getattr(head, "nk", 0) or 0)
    decoded, raw = (out, None) if isinstance(out, torch.Tensor) else (None, None)
    if isinstance(out, tuple | list) and len(out) == 2 and isinstance(out[0], torch.Tensor):
        decoded, raw = out
    if decoded is None or decoded.ndim != 3 or decoded.shape[1] != 4 + nc + nk:
        shape = getattr(decoded, "shape", None)
        raise ConfigError(
            f"unexpected output of the {name} head (decoded {shape}, want "
            f"(1, {4 + nc + nk}, anchors)): this Ultralytics release is not "
            "supported by pickpoint explain"
        )
    logits = kpts = None
    if isinstance(raw, dict):
        raw = raw.get("one2many", raw)
        logits, kpts = raw.get("scores"), raw.get("kpts")
    elif isinstance(raw, tuple) and len(raw) == 2 and isinstance(raw[1], torch.Tensor):
        raw, kpts = raw  # older Pose: (per-level maps, raw keypoints)
    if isinstance(raw, list | tuple) and raw and all(isinstance(m, torch.Tensor) for m in raw):
        logits = _cat_levels(raw)[:, -nc:]  # older Detect maps: 4 * reg_max box bins, then nc
    anchors = decoded.shape[2]
    if logits is not None and tuple(logits.shape[1:]) != (nc, anchors):
        logits = None
    if kpts is not None and tuple(kpts.shape[1:]) != (nk, anchors):
        kpts = None
    return HeadOutput(
        decoded[0], None if logits is None else logits[0], None if kpts is None else kpts[0], nc, nk
    )


def net_of(model: Any) -> Any:
    net = getattr(model, "model", None)
    net = net if hasattr(net, "model") and hasattr(net, "forward") else model
    if not hasattr(net, "model") or not len(net.model):
        raise ConfigError(f"{type(model).__name__} is not an Ultralytics model")
    return net


def resolve_layers(model: Any, layer: int | Sequence[int] | None = None) -> tuple[int, ...]:
    """Layer indices to hook: ``layer`` checked against the model, or the head's inputs.

    Raises:
        ConfigError: an index outside ``0 .. len(layers) - 2`` (the last layer is the head).
    """
    net = net_of(model)
    n = len(net.model)
    head = net.model[-1]
    f = head.f if isinstance(head.f, list | tuple) else [head.f]
    default = tuple(int(i) if i >= 0 else n - 1 + int(i) for i in f)
    if layer is None:
        return default
    items = [layer] if isinstance(layer, int | np.integer) else list(layer)
    out = []
    for i in items:
        if isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < n - 1:
            raise ConfigError(
                f"layer {i!r} is out of range: this model's layers are 0..{n - 2} "
                f"(layer {n - 1} is its {type(head).__name__} head; the default "
                f"hooks the head's inputs {list(default)})"
            )
        out.append(int(i))
    if not out:
        raise ConfigError("give at least one layer index")
    return tuple(dict.fromkeys(out))
