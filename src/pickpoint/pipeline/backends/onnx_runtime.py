"""``OnnxYOLO``: an Ultralytics model's ``predict`` on ONNX Runtime, with NumPy results.

The per-frame path is NumPy, OpenCV and ONNX Runtime only (no torch): :mod:`.onnx_ops`
letterboxes and normalises exactly as Ultralytics' predictor, the session runs the exported
graph (:mod:`.onnx_export`), and the NMS and scaling back to the image replicate Ultralytics'.
What the methods read - ``r.boxes.xyxy/.cls/.conf/.data``, ``r.keypoints.xy/.conf/.data``,
``r.orig_shape`` and the ``.cpu().numpy()`` chains on them - is provided by :class:`NumpyBoxes`,
:class:`NumpyKeypoints` and :class:`NumpyResults` over :class:`HostArray`.

The wrapped Ultralytics model stays reachable for its metadata (``names``, ``task``,
``model.yaml``, ``model.kpt_shape``, ``ckpt['train_args']``...), which the pipeline reads once
at construction; other attributes are looked up on it as well.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError, ShapeError
from pickpoint.models.checkpoints import trained_imgsz
from pickpoint.pipeline.backends import onnx_ops
from pickpoint.pipeline.backends.onnx_export import export_onnx

__all__ = ["HostArray", "NumpyBoxes", "NumpyKeypoints", "NumpyResults", "OnnxYOLO"]


class HostArray(np.ndarray):
    """An ndarray that answers the torch-tensor calls the methods chain on results:
    ``.cpu()`` returns itself, ``.numpy()`` a plain ``np.ndarray`` view."""

    def cpu(self) -> HostArray:
        return self

    def numpy(self) -> np.ndarray:
        return self.view(np.ndarray)


def _host(a: np.ndarray) -> HostArray:
    return np.asarray(a).view(HostArray)


@dataclass
class NumpyBoxes:
    """Kept detections of one image, ``data`` (N, 6) float32 ``x0 y0 x1 y1 conf cls`` in
    original-image pixels (as ``ultralytics.engine.results.Boxes``)."""

    data: HostArray

    def __len__(self) -> int:
        return int(self.data.shape[0])

    @property
    def xyxy(self) -> HostArray:
        """(N, 4) box corners, pixels."""
        return self.data[:, :4]

    @property
    def conf(self) -> HostArray:
        """(N,) scores."""
        return self.data[:, 4]

    @property
    def cls(self) -> HostArray:
        """(N,) class ids (as float, like Ultralytics)."""
        return self.data[:, 5]

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.data.shape)


@dataclass
class NumpyKeypoints:
    """Keypoints of the kept detections, ``data`` (N, K, 2|3) float32: x, y in original-image
    pixels (clipped to it) and, for 3, the confidence (as Ultralytics ``Keypoints``)."""

    data: HostArray

    def __len__(self) -> int:
        return int(self.data.shape[0])

    @property
    def xy(self) -> HostArray:
        """(N, K, 2) pixels."""
        return self.data[..., :2]

    @property
    def conf(self) -> HostArray | None:
        """(N, K) confidences, or ``None`` for 2-value keypoints."""
        return self.data[..., 2] if self.data.shape[-1] == 3 else None

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.data.shape)


@dataclass
class NumpyResults:
    """One image's prediction: ``boxes``, ``keypoints`` (``None`` for detect models),
    ``orig_shape`` (h, w) and the class ``names``."""

    boxes: NumpyBoxes
    keypoints: NumpyKeypoints | None
    orig_shape: tuple[int, int]
    names: dict[int, str]

    def __len__(self) -> int:
        return len(self.boxes)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _providers(device: str | None) -> list[Any]:
    """ORT providers for the config's device: CUDA when a GPU is named and ORT has CUDA."""
    import onnxruntime as ort

    text = str(device if device is not None else "cpu").strip().lower()
    if text in ("", "cpu"):
        return ["CPUExecutionProvider"]
    if "CUDAExecutionProvider" not in ort.get_available_providers():
        warnings.warn(
            f"device {device!r} asks for a GPU but this onnxruntime has no CUDA provider "
            "(install onnxruntime-gpu); running ONNX Runtime on the CPU",
            UserWarning,
            stacklevel=3,
        )
        return ["CPUExecutionProvider"]
    first = text.removeprefix("cuda").lstrip(":").split(",")[0]
    return [("CUDAExecutionProvider", {"device_id": int(first) if first.isdigit() else 0}),
            "CPUExecutionProvider"]  # fmt: skip


class OnnxYOLO:
    """An Ultralytics model run by ONNX Runtime.

    Args:
        model: an Ultralytics ``YOLO`` (``PickpointYOLO``) loaded from a checkpoint.
        device: ``"cpu"`` or a GPU (``"0"``, ``"cuda:0"``): CUDA provider when installed.
        imgsz: size the graph is traced at (``None``: the checkpoint's training size); every
            input size runs (dynamic axes).
        threads: intra-op threads (``None``: the cores this process may use); they sleep rather
            than spin between operators.

    Example:
        >>> onnx = OnnxYOLO(PickpointYOLO("starbl-yolo-synth.pt"))  # doctest: +SKIP
        >>> r = onnx.predict(x, imgsz=256, conf=0.4)[0]  # doctest: +SKIP
        >>> r.boxes.xyxy.cpu().numpy().shape  # doctest: +SKIP
        (3, 4)
    """

    def __init__(
        self, model: Any, device: str = "cpu", imgsz: int | None = None, threads: int | None = None
    ) -> None:
        import onnxruntime as ort

        self.yolo = model
        self.model = model.model  # the nn.Module: yaml, kpt_shape, stride (metadata only)
        self.names = {int(k): str(v) for k, v in model.names.items()}
        self.task = model.task
        self.ckpt = getattr(model, "ckpt", None) or {}
        self.ckpt_path = model.ckpt_path
        self.model_name = getattr(model, "model_name", None) or self.ckpt_path
        self.imgsz = int(imgsz) if imgsz else trained_imgsz(self)
        stride = getattr(self.model, "stride", 32)
        self.stride = (
            int(max(np.asarray(stride, dtype=float).reshape(-1))) if stride is not None else 32
        )
        kpt = getattr(self.model, "kpt_shape", None)
        self.kpt_shape = tuple(int(v) for v in kpt) if kpt is not None else None
        yaml = getattr(self.model, "yaml", None) or {}
        self.channels = int(yaml.get("channels", 3)) if isinstance(yaml, dict) else 3
        self.onnx_path = export_onnx(model, self.imgsz)
        opts = ort.SessionOptions()
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.intra_op_num_threads = int(threads or _cores())
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        # No busy-waiting between ops: with the cores shared (a robot computer also runs the
        # camera driver and the planner) spinning threads took up to 2.3x longer per frame
        # (docs/benchmarks.md, "Inference backends", lever "spinning on").
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        opts.log_severity_level = 3
        self.session = ort.InferenceSession(
            str(self.onnx_path), sess_options=opts, providers=_providers(device)
        )
        self.input_name = self.session.get_inputs()[0].name
        self.device = device

    def __getattr__(self, name: str) -> Any:  # other metadata of the wrapped Ultralytics model
        if name in ("yolo", "__setstate__") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.yolo, name)

    def __repr__(self) -> str:
        return f"OnnxYOLO({self.onnx_path.name}, providers={self.session.get_providers()})"

    # ---- the per-frame path (NumPy, OpenCV, ONNX Runtime) ------------------------------------
    def _images(self, source: Any) -> list[np.ndarray]:
        items = list(source) if isinstance(source, list | tuple) else [source]
        if not items:
            raise ShapeError("OnnxYOLO.predict: the list of images is empty")
        out = []
        for i, im in enumerate(items):
            if not isinstance(im, np.ndarray):
                raise ShapeError(
                    f"OnnxYOLO.predict: images[{i}] must be an (H, W, C) uint8 array in the "
                    f"network's order, got {type(im).__name__}"
                )
            if im.dtype == np.uint16:  # as Ultralytics' loader: 16-bit scaled to 8 bits
                im = (im >> 8).astype(np.uint8)
            im = np.atleast_3d(im)
            if im.dtype != np.uint8 or im.ndim != 3 or not all(im.shape):
                raise ShapeError(
                    f"OnnxYOLO.predict: images[{i}] must be an (H, W, C) uint8 array, got "
                    f"{im.shape} {im.dtype}"
                )
            if im.shape[2] != self.channels:
                raise ShapeError(
                    f"OnnxYOLO.predict: images[{i}] has {im.shape[2]} channels, the model "
                    f"{self.model_name} takes {self.channels}"
                )
            out.append(im)
        return out

    def predict(
        self,
        source: np.ndarray | Sequence[np.ndarray],
        imgsz: int | Sequence[int] | None = None,
        conf: float = 0.25,
        iou: float = 0.7,
        max_det: int = 300,
        device: str | None = None,
        verbose: bool = False,
        classes: Sequence[int] | None = None,
        agnostic_nms: bool = False,
        **kwargs: Any,
    ) -> list[NumpyResults]:
        """Ultralytics ``predict`` for arrays: one :class:`NumpyResults` per image, the images
        of a call as one batch.

        Args:
            source: an (H, W, C) uint8 image or a list of them, in the network's channel order
                (3-channel: BGR, reversed to RGB as Ultralytics does; 4-channel: unchanged).
            imgsz: network size, an int or (h, w), rounded up to the stride; ``None``: the
                traced size. conf, iou, max_det, classes, agnostic_nms: as Ultralytics.
            device: ignored (the session's providers were chosen at construction).
        """
        if kwargs:
            raise ConfigError(
                f"OnnxYOLO.predict: unsupported argument(s) {sorted(kwargs)}; the ONNX backend "
                "takes imgsz, conf, iou, max_det, classes, agnostic_nms (use backend 'torch')"
            )
        if not (0.0 <= conf <= 1.0 and 0.0 <= iou <= 1.0):
            raise ConfigError(
                f"OnnxYOLO.predict: conf and iou must be in [0, 1], got {conf}, {iou}"
            )
        images = self._images(source)
        size = onnx_ops.check_imgsz(self.imgsz if imgsz is None else imgsz, self.stride)
        x = onnx_ops.preprocess(images, size, self.stride)
        raw = self.session.run(None, {self.input_name: x})[0]
        nc = 0 if self.task == "detect" else len(self.names)
        dets = onnx_ops.non_max_suppression(
            raw, conf, iou, max_det=max_det, nc=nc, classes=classes, agnostic=agnostic_nms
        )
        return [
            self._result(d, x.shape[2:], im.shape[:2]) for d, im in zip(dets, images, strict=True)
        ]

    def __call__(self, source: Any, **kwargs: Any) -> list[NumpyResults]:
        return self.predict(source, **kwargs)

    def _result(
        self, det: np.ndarray, in_shape: tuple[int, int], orig: tuple[int, int]
    ) -> NumpyResults:
        boxes = det[:, :6].copy()
        onnx_ops.scale_boxes(in_shape, boxes[:, :4], orig)
        kps = None
        if self.task == "pose" and self.kpt_shape is not None:
            k = det[:, 6:].reshape(len(det), *self.kpt_shape).copy()
            kps = NumpyKeypoints(_host(onnx_ops.scale_coords(in_shape, k, orig)))
        return NumpyResults(NumpyBoxes(_host(boxes)), kps, (int(orig[0]), int(orig[1])), self.names)
