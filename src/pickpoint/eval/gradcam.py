"""Grad-CAM heat maps for single detections of pickpoint's YOLO models (seed 001 §2.7, §3.4,
Fig. 10).

Grad-CAM (Selvaraju et al. 2017, seed 001 ref. [41]) explains one scalar score ``y`` by the
feature maps ``A_k`` (channels k = 1..C, each h x w) of a chosen layer::

    alpha_k = mean_ij  dy / dA_k[i, j]        channel weight: the spatial mean of the gradient
    L       = ReLU( sum_k alpha_k A_k )       (h, w): positive evidence for y only

upsampled bilinearly to the network input, the letterbox padding cropped off, resized to the
image and divided by its maximum: a map in [0, 1] over the image's pixels (0 = no evidence).

Target ``y`` of a detection: the class **logit** (before the sigmoid) of the one anchor that
produced it, for the detection's class. Detections from :meth:`GradCAM.detections` (the same
letterbox, forward pass and NMS as ``model.predict``) carry their anchor exactly; a box given
by the caller is matched to the anchor whose decoded box has the highest IoU with it among the
anchors whose best class is the box's class (all anchors if none is). The sigmoid is monotone,
so for one anchor the logit's map equals the probability's up to a positive factor, which the
normalisation removes; the logit does not saturate (a score that rounds to 1.0 in float32
still has a gradient).
For pose models the target can instead be keypoint ``k``'s visibility logit at the anchor
(``keypoint=k``): seed 001 Fig. 10 compares where the models look for the stem keypoint.

Layers: by default the inputs of the head, ``model.model[-1].f`` (the neck's P3/P4/P5 outputs,
e.g. layers 16, 19, 22 of StarBL-YOLO), any layer index otherwise. Each hooked layer gets its
own map, normalised to [0, 1]; the shown map is their sum, normalised again. An anchor on one
scale depends on the finer neck levels through the bottom-up path, not on the coarser ones: a
P3 anchor's score has zero gradient at P4/P5, whose maps are empty and add nothing
(:attr:`Explanation.layer_cams` keeps each one). docs/explain.md says what the map does not say.

Implementation: forward hooks keep the layers' outputs, ``torch.autograd.grad`` of the target
with respect to them gives the gradients (one backward per detection over the retained graph).
No Grad-CAM library: ``grad-cam`` (PyPI) calls ``model(x)`` and hands the output to target
callables, but Ultralytics 8.4 heads return a ``(decoded, raw dict)`` tuple whose anchors must
be matched to the detection, so a wrapper model and an anchor target would be needed anyway;
the part such a library saves is a few lines. The head output layouts read are listed in
:mod:`pickpoint.eval._gradcam_io`.

Example:
    >>> from pickpoint.models import PickpointYOLO  # doctest: +SKIP
    >>> for det, cam in explain(PickpointYOLO("best.pt"), frame, conf=0.5):  # doctest: +SKIP
    ...     png = overlay_heatmap(frame.color, cam)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.eval import _gradcam_io as io
from pickpoint.eval._gradcam_detection import (
    Detection,
    Explanation,
    NoDetectionsError,
    match_anchor,
    select,
)
from pickpoint.eval._gradcam_io import resolve_layers
from pickpoint.models.checkpoints import trained_imgsz
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

__all__ = [
    "Detection",
    "Explanation",
    "GradCAM",
    "NoDetectionsError",
    "combine_maps",
    "explain",
    "gradcam_map",
    "match_anchor",
    "overlay_heatmap",
    "resolve_layers",
]


def _normalise(cam: np.ndarray) -> np.ndarray:
    top = float(cam.max()) if cam.size else 0.0
    if not np.isfinite(top) or top <= 0:
        return np.zeros(cam.shape, np.float32)
    return (cam / top).astype(np.float32)


def _np(v: Any) -> np.ndarray:
    if hasattr(v, "detach"):  # a tensor
        v = v.detach().cpu().double().numpy()
    return np.asarray(v, np.float64)


def _raw_cam(activations: Any, gradients: Any) -> np.ndarray:
    """``ReLU(sum_k mean(G_k) A_k)`` before normalisation, (h, w) float64."""
    a, g = (
        v[0] if v.ndim == 4 and v.shape[0] == 1 else v for v in map(_np, (activations, gradients))
    )
    if a.ndim != 3 or a.shape != g.shape:
        raise ShapeError(
            f"activations and gradients must both be (C, h, w) (or (1, C, h, w)), "
            f"got {a.shape} and {g.shape}"
        )
    weights = g.mean(axis=(1, 2))  # alpha_k
    return np.maximum(np.tensordot(weights, a, axes=1), 0.0)


def gradcam_map(activations: Any, gradients: Any) -> np.ndarray:
    """Grad-CAM of one layer: (C, h, w) activations and gradients -> (h, w) float32 in [0, 1].

    ``ReLU(sum_k mean(G_k) * A_k) / max`` (see the module docstring); all zeros when nothing is
    positive. Numpy arrays or tensors, with or without a batch axis of 1.

    Example:
        >>> a = np.array([[[1, 0], [0, 0]], [[0, 0], [0, 2]]], float)
        >>> g = np.stack([np.ones((2, 2)), np.full((2, 2), 0.25)])
        >>> gradcam_map(a, g).tolist()
        [[1.0, 0.0], [0.0, 0.5]]
    """
    return _normalise(_raw_cam(activations, gradients))


def combine_maps(maps: Sequence[np.ndarray]) -> np.ndarray:
    """Per-layer (H, W) maps -> one: each normalised to [0, 1], summed, normalised again."""
    if not maps:
        raise ConfigError("combine_maps needs at least one map")
    return _normalise(np.sum([_normalise(np.asarray(m, np.float64)) for m in maps], axis=0))


def overlay_heatmap(image_rgb: np.ndarray, cam: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """``(1 - alpha) * image + alpha * JET(cam)``: (H, W, 3) uint8 RGB.

    ``cam`` (h, w) in [0, 1] (resized bilinearly when its size differs from the image's) is
    coloured with OpenCV's ``COLORMAP_JET`` (0 dark blue, 1 dark red).
    """
    img = np.asarray(image_rgb)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ShapeError(f"image must be (H, W, 3) uint8 RGB, got {img.shape} {img.dtype}")
    cam = np.asarray(cam, np.float32)
    if cam.ndim != 2 or not np.isfinite(cam).all():
        raise ShapeError(f"cam must be a finite (H, W) map, got shape {cam.shape}")
    if not 0.0 <= alpha <= 1.0:
        raise ConfigError(f"alpha must be in [0, 1], got {alpha}")
    if cam.shape != img.shape[:2]:
        cam = cv2.resize(cam, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
    code = np.rint(np.clip(cam, 0.0, 1.0) * 255).astype(np.uint8)
    heat = cv2.applyColorMap(code, cv2.COLORMAP_JET)[..., ::-1].astype(np.float32)
    return np.rint((1.0 - alpha) * img + alpha * heat).astype(np.uint8)


class GradCAM:
    """One frame through one model, ready to explain any of its detections.

    Runs the network once (eval mode, the predictor's letterbox) with forward hooks on
    ``layer`` (default: the head's inputs); :meth:`detections` are ``model.predict``'s, and
    :meth:`explain` computes a detection's map from the retained graph.

    Args:
        model: an Ultralytics / :class:`~pickpoint.models.PickpointYOLO` model (or its
            ``nn.Module``) with a ``Detect`` or ``Pose`` head, 3 or 4 input channels.
        image: see :func:`~pickpoint.eval._gradcam_io.network_input`: an RGBDFrame, an RGB or
            R, G, B, D uint8 array, or (``encoded=True``) the network-order array.
        layer: layer index or indices to hook.
        imgsz: network input size (default: the checkpoint's training size, else 640).
        near_mm, far_mm: depth range of the encoding (the pipeline's defaults).

    Attributes:
        image_rgb: (H, W, 3) uint8 RGB to draw on. names: class id -> name.
    """

    def __init__(
        self,
        model: Any,
        image: Any,
        layer: int | Sequence[int] | None = None,
        *,
        imgsz: int | None = None,
        encoded: bool = False,
        near_mm: float = NEAR_MM,
        far_mm: float = FAR_MM,
    ) -> None:
        import torch

        from pickpoint.rgbd.encodings import encoding_of_model
        from pickpoint.rgbd.frame import RGBDFrame

        self.net = net = io.net_of(model)
        self.head = head = net.model[-1]
        self.layers = io.resolve_layers(net, layer)
        names = getattr(model, "names", None) or getattr(net, "names", {}) or {}
        self.names = {int(k): str(v) for k, v in dict(names).items()}
        enc = encoding_of_model(model)
        x = io.network_input(image, enc, near_mm, far_mm, encoded)
        if isinstance(image, RGBDFrame):
            self.image_rgb = np.ascontiguousarray(image.color)
        elif encoded:
            self.image_rgb = io.display_rgb(x, enc)
        else:
            self.image_rgb = np.ascontiguousarray(np.asarray(image)[..., :3])
        size = int(imgsz or trained_imgsz(model))
        if size < 32:
            raise ConfigError(f"imgsz must be at least 32 pixels, got {size}")
        p = next(net.parameters())
        boxed, self.geometry = io.letterbox(x, size, int(max(head.stride)))
        t = io.to_tensor(boxed, p.device, p.dtype).requires_grad_(True)  # graph even if frozen
        acts: dict[int, Any] = {}
        hooks = [
            net.model[i].register_forward_hook(lambda m, a, out, i=i: acts.__setitem__(i, out))
            for i in self.layers
        ]
        training = net.training
        try:
            net.eval()
            if hasattr(head, "shape"):
                head.shape = None  # anchors cached under predict's inference_mode can't backprop
            with torch.enable_grad():
                out = net(t)
        finally:
            for h in hooks:
                h.remove()
            net.train(training)
        for i in self.layers:
            a = acts.get(i)
            if not isinstance(a, torch.Tensor) or a.ndim != 4:
                raise ConfigError(
                    f"layer {i} ({type(net.model[i]).__name__}) does not output a "
                    "(1, C, h, w) feature map; choose another --layer"
                )
        self.acts = [acts[i] for i in self.layers]
        self.out = io.parse_head_output(out, head)
        h1, w1 = boxed.shape[:2]
        self._levels = np.cumsum([(h1 // int(s)) * (w1 // int(s)) for s in head.stride])
        self._dets: dict[tuple[float, float, int], list[Detection]] = {}

    def _name(self, c: int) -> str:
        return self.names.get(c, str(c))

    def class_id(self, name: str) -> int:
        """The class id of ``name``; :class:`ConfigError` listing the names when unknown."""
        for c, n in self.names.items():
            if n == name:
                return c
        raise ConfigError(
            f"unknown class {name!r}: this model's classes are "
            f"{', '.join(repr(n) for n in self.names.values())}"
        )

    def detections(
        self, conf: float = 0.25, iou: float = 0.7, max_det: int = 300
    ) -> list[Detection]:
        """``model.predict``'s detections of the frame (same NMS), best first, with anchors."""
        from ultralytics.utils.nms import non_max_suppression

        for v, what in ((conf, "conf"), (iou, "iou")):
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"{what} must be in [0, 1], got {v}")
        key = (float(conf), float(iou), int(max_det))
        if key not in self._dets:
            o = self.out
            rows, idx = non_max_suppression(
                o.decoded.detach()[None], conf, iou, max_det=max_det, nc=o.nc, return_idxs=True
            )
            rows, idx = rows[0].cpu().double().numpy(), idx[0].cpu().numpy()
            boxes = self.geometry.to_image(rows[:, :4])
            kpt_shape = getattr(self.head, "kpt_shape", None)
            dets = []
            for k, (r, b, a) in enumerate(zip(rows, boxes, idx, strict=True)):
                kp = None
                if o.nk and kpt_shape:
                    kp = r[6:].reshape(int(kpt_shape[0]), int(kpt_shape[1])).copy()
                    kp[:, :2] = self.geometry.points_to_image(kp[:, :2])
                    kp = kp.astype(np.float32)
                dets.append(Detection(b, int(r[5]), float(r[4]), int(a), k, kp))
            self._dets[key] = dets
        return list(self._dets[key])

    def _anchor(self, det: Detection) -> Detection:
        if det.anchor is not None:
            if not 0 <= det.anchor < self.out.decoded.shape[1]:
                raise ConfigError(
                    f"anchor {det.anchor} is out of range: the head has "
                    f"{self.out.decoded.shape[1]} anchors"
                )
            if det.class_id is not None:
                return det
        d = self.out.decoded.detach().cpu().double().numpy()
        xy, wh = d[:2].T, d[2:4].T
        scores = (
            self.out.cls_logits
            if self.out.cls_logits is not None
            else self.out.decoded[4 : 4 + self.out.nc]
        )
        scores = scores.detach().cpu().double().numpy()
        if det.anchor is not None:
            return replace(det, class_id=int(scores[:, det.anchor].argmax()))
        if det.class_id is not None and not 0 <= det.class_id < self.out.nc:
            raise ConfigError(
                f"class id {det.class_id} is out of range: the model has {self.out.nc} classes"
            )
        a = match_anchor(
            self.geometry.to_input(det.xyxy), np.c_[xy - wh / 2, xy + wh / 2], scores, det.class_id
        )
        return replace(
            det,
            anchor=a,
            class_id=int(scores[:, a].argmax()) if det.class_id is None else det.class_id,
        )

    def _target(self, det: Detection, keypoint: int | None) -> tuple[Any, str]:
        o, a = self.out, det.anchor
        if keypoint is None:
            rows = o.cls_logits if o.cls_logits is not None else o.decoded[4 : 4 + o.nc]
            return rows[det.class_id, a], "class"
        shape = getattr(self.head, "kpt_shape", None)
        if not o.nk or not shape:
            raise ConfigError(
                f"keypoint targets need a pose model; this one has a "
                f"{type(self.head).__name__} head"
            )
        k_n, ndim = int(shape[0]), int(shape[1])
        if isinstance(keypoint, bool) or not 0 <= keypoint < k_n:
            raise ConfigError(
                f"keypoint {keypoint!r} is out of range: the model has {k_n} "
                f"keypoints (0..{k_n - 1})"
            )
        if ndim < 3:
            raise ConfigError(
                "keypoint targets need keypoint confidences (kpt_shape [K, 3]); "
                f"this model's kpt_shape is {list(shape)}"
            )
        row = ndim * keypoint + 2
        value = o.kpt_raw[row, a] if o.kpt_raw is not None else o.decoded[4 + o.nc + row, a]
        return value, f"keypoint:{keypoint}"

    def explain(self, det: Detection, keypoint: int | None = None) -> Explanation:
        """Grad-CAM of one detection (see the module docstring for the target)."""
        import torch

        det = self._anchor(det)
        score, target = self._target(det, keypoint)
        grads = torch.autograd.grad(score, self.acts, retain_graph=True, allow_unused=True)
        h1, w1 = self.geometry.input_hw
        cams = []
        for act, grad in zip(self.acts, grads, strict=True):
            g = torch.zeros_like(act) if grad is None else grad
            raw = _raw_cam(act, g).astype(np.float32)
            up = cv2.resize(raw, (w1, h1), interpolation=cv2.INTER_LINEAR)
            cams.append(_normalise(np.maximum(self.geometry.map_to_image(up), 0)))
        level = int(np.searchsorted(self._levels, det.anchor, side="right"))
        stride = int(self.head.stride[min(level, len(self.head.stride) - 1)])
        return Explanation(
            det,
            combine_maps(cams),
            self.layers,
            tuple(cams),
            target,
            float(score.detach()),
            stride,
            self._name(int(det.class_id)),
        )


def explain(
    model: Any,
    image: Any,
    detections: Any = None,
    layer: int | Sequence[int] | None = None,
    *,
    conf: float = 0.25,
    iou: float = 0.7,
    keypoint: int | None = None,
    **kwargs: Any,
) -> list[Explanation]:
    """Grad-CAM maps of chosen detections of ``image``: a list of :class:`Explanation`, each
    unpacking as ``(detection, cam)``.

    ``detections``: None (every detection above ``conf``), a class name, a detection index or
    a list of them, a float (N, 4) / (4,) array of boxes in image pixels (matched to anchors), or a
    list of :class:`Detection`. ``kwargs`` go to :class:`GradCAM` (``imgsz``, ``encoded``, ...).

    Raises:
        ConfigError: an unknown class name, a layer out of range, a bad threshold.
        NoDetectionsError: nothing above ``conf`` (of that class), or an index past the end.
    """
    cam = GradCAM(model, image, layer, **kwargs)
    return [cam.explain(d, keypoint) for d in select(cam, detections, conf, iou)]
