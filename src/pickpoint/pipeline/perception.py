"""``HarvestPerception``: one RGB-D frame in, harvest targets in robot coordinates out.

The generic driver of every method (docs/decisions.md, "Methods"). Stages, each timed in
``HarvestResult.timings_ms``:

1. ``encode``: register depth to colour and build the network input with the encoding the model
   declares (:mod:`pickpoint.rgbd.encodings`; the tensor equals the training dataloader's);
2. ``model``: the method runs the network (Ultralytics ``predict``, NMS included);
3. ``post``: the method turns the raw output into targets with named points
   (:mod:`pickpoint.pipeline.methods`, one module per seed);
4. ``3d``: shared by all methods - robust depth at every named point (seed 002 §2.2.4),
   back-projection, ``T_base_camera``, working-distance filter (seed 000 §2.1.3), duplicates and
   harvest order on the primary point (:mod:`pickpoint.pipeline.spatial`).
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import CalibrationError, ConfigError, PickpointError, ShapeError
from pickpoint.models.checkpoints import trained_imgsz
from pickpoint.pipeline.backends import backend_of, wrap_model
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.pipeline.methods import (
    FrameInputs,
    Method,
    MethodOutput,
    get_method,
    method_for_model,
)
from pickpoint.pipeline.ordering import order_targets
from pickpoint.pipeline.result import HarvestResult
from pickpoint.pipeline.spatial import box_depth_m, duplicates, point_depth_m
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.encode import decode_depth, to_network_order
from pickpoint.rgbd.encodings import Encoding, encoding_of_model
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.geometry import back_project, transform_points
from pickpoint.rgbd.transforms import check_rigid_transform

__all__ = ["HarvestPerception", "DepthRequiredError", "NoRigWarning", "model_channels"]


class DepthRequiredError(PickpointError, ValueError):
    """An RGB-D model was given a frame without depth."""


class NoRigWarning(UserWarning):
    """Frames reach :class:`HarvestPerception` without a camera rig: depth is measured but no
    3D point, base-frame point or harvest order can be computed. Issued once per instance."""


NO_RIG_MESSAGE = (
    "no camera rig (intrinsics) given and the frame carries none: depth is measured, but no 3D "
    "picking points (xyz_camera, xyz_base) and no harvest order will be computed; pass a rig "
    "(CLI: --rig RIG.yaml, or a rig.yaml beside the frames)"
)


def model_channels(model: Any) -> int:
    """Input channels of an Ultralytics model (from its YAML, else its first convolution)."""
    import torch

    net = getattr(model, "model", model)
    yaml = getattr(net, "yaml", None)
    if isinstance(yaml, dict) and "channels" in yaml:
        return int(yaml["channels"])
    for m in net.modules():
        if isinstance(m, torch.nn.Conv2d):
            return int(m.in_channels)
    raise ConfigError("cannot tell the model's input channels")


def _load_model(
    model: Any, trust_checkpoint: bool = False, method: str | None = None
) -> tuple[Any, str]:
    if isinstance(model, str | Path):
        from pickpoint.models import PickpointYOLO

        text = str(model)
        if text == "default":  # the shipped model of the method (StarBL-YOLO without one)
            from pickpoint.pipeline.weights import SHIPPED_WEIGHTS, default_weights

            text = str(default_weights(method if method in SHIPPED_WEIGHTS else None))
        yolo = PickpointYOLO(text, trust_checkpoint=trust_checkpoint)
        return yolo, Path(text).stem if text.endswith(".pt") else text
    name = getattr(model, "model_name", None) or type(model).__name__
    return model, Path(str(name)).stem


class HarvestPerception:
    """The per-frame perception call of a harvesting robot.

    Args:
        model: an Ultralytics ``YOLO`` pose model, a checkpoint path, a packaged model name, or
            ``"default"`` for the shipped synthetic-data model of the method (StarBL-YOLO
            unless ``method``/``config.method`` names another with shipped weights, e.g.
            ``ctd``: YOLOv7-tiny-CTD).
        rig: camera rig used when a frame carries none; its colour size must match the frames.
            Without any rig there is no 3D: the first such frame issues one
            :class:`NoRigWarning` per instance.
        T_base_camera: (4, 4) pose of the camera optical frame in the robot base frame (metres);
            identity (base = camera) when omitted. Checked as a rigid motion in metres
            (:func:`pickpoint.rgbd.transforms.check_rigid_transform`): a scaled, mirrored,
            non-finite or millimetre transform raises :class:`CalibrationError`.
        config: :class:`PerceptionConfig`.
        trust_checkpoint: load a checkpoint path with full trust (code in it runs); the default
            restricted loading refuses such files (docs/trust.md).
        backend: inference backend, overriding ``config.backend``: ``"auto"``, ``"onnx"``
            (ONNX Runtime on the checkpoint's cached export) or ``"torch"``
            (:mod:`pickpoint.pipeline.backends`). The one used is :attr:`backend`.

    Example:
        >>> perceive = HarvestPerception("default", rig)  # doctest: +SKIP
        >>> result = perceive(RGBDFrame.load("c.png", "d.png", rig))  # doctest: +SKIP
        >>> result.xyz_base[result.harvest_sequence[0]]  # doctest: +SKIP
    """

    def __init__(
        self,
        model: Any = "default",
        rig: CameraRig | None = None,
        T_base_camera: np.ndarray | None = None,
        config: PerceptionConfig | None = None,
        trust_checkpoint: bool = False,
        method: str | type[Method] | None = None,
        backend: str | None = None,
    ) -> None:
        self.config = config or PerceptionConfig()
        wanted = method if isinstance(method, str) else getattr(method, "name", None)
        self.model, self.model_name = _load_model(
            model, trust_checkpoint, wanted or self.config.method
        )
        self.model = wrap_model(
            self.model,
            self.config.backend if backend is None else backend,
            device=self.config.device,
        )
        #: the inference backend actually used, ``"torch"`` or ``"onnx"``
        self.backend: str = backend_of(self.model)
        self.channels = model_channels(self.model)
        self.encoding: Encoding = encoding_of_model(self.model)
        if self.encoding.channels != self.channels:
            raise ConfigError(
                f"model {self.model_name} takes {self.channels} channels but declares the "
                f"{self.encoding.channels}-channel encoding {self.encoding.name!r}"
            )
        self.names = {int(k): str(v) for k, v in self.model.names.items()}
        chosen = method or self.config.method or method_for_model(self.model)
        method_cls = get_method(chosen) if isinstance(chosen, str) else chosen
        if not (isinstance(method_cls, type) and issubclass(method_cls, Method)):
            raise ConfigError(f"method must be a name or a Method subclass, got {chosen!r}")
        self.method: Method = method_cls(self.config, self.names)
        self.method.check_model(self.model, self.model_name)
        self.pickable_ids = self.method.pickable_ids
        self.point_names = tuple(self.method.point_names)
        self._primary = self.point_names.index(self.method.primary_point)
        self.imgsz = self.config.imgsz or trained_imgsz(self.model)
        self.rig = rig
        # A scaled, mirrored, non-finite or millimetre hand-eye result would silently move
        # every target in the base frame: refuse it (docs/trust.md).
        self.T_base_camera = (
            np.eye(4)
            if T_base_camera is None
            else check_rigid_transform(T_base_camera, "T_base_camera")
        )
        self._warned_no_rig = False

    # ---- stage 1 ----------------------------------------------------------------------------
    def _frame_rig(self, frame: RGBDFrame) -> CameraRig | None:
        rig = frame.rig or self.rig
        if rig is not None and frame.rig is None:
            h, w = frame.shape
            if (rig.color.width, rig.color.height) != (w, h):
                raise CalibrationError(
                    f"rig colour size {rig.color.width}x{rig.color.height} does not match the "
                    f"image size {w}x{h} of frame {frame.frame_id or '<unnamed>'}"
                )
        return rig

    def prepare(self, frame: RGBDFrame | np.ndarray) -> tuple[np.ndarray, np.ndarray | None, Any]:
        """Network input (H, W, C) uint8 in the training dataloader's order, depth mm, rig.

        ``frame`` is an :class:`RGBDFrame` (encoded with the model's declared encoding), an
        (H, W, 3) RGB image (``rgb`` models only) or an (H, W, 4) fused R, G, B, D image
        (``rgb``/``bgrd`` models; depth decoded from its 8-bit code for 3D).
        """
        cfg = self.config
        if isinstance(frame, RGBDFrame):
            rig = self._frame_rig(frame)
            if rig is not None and frame.rig is None:
                frame = RGBDFrame(frame.color, frame.depth, rig, frame.frame_id)
            frame = frame.registered()
            return self.encoding.encode(frame, cfg.near_mm, cfg.far_mm), frame.depth, rig
        arr = np.asarray(frame)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.dtype != np.uint8:
            raise ShapeError(
                "frame must be an RGBDFrame or an (H, W, 3|4) uint8 image, "
                f"got {arr.shape} {arr.dtype}"
            )
        if self.encoding.name not in ("rgb", "bgrd"):
            raise ShapeError(
                f"model {self.model_name} takes the {self.encoding.name!r} encoding "
                f"({self.encoding.order_text}), built from colour and depth: pass an RGBDFrame"
            )
        if arr.shape[2] == 3:
            if self.channels == 4:
                raise DepthRequiredError(
                    f"model {self.model_name} takes RGB-D input (4 channels) but the frame has "
                    "no depth: pass an RGBDFrame with depth (CLI: --depth DEPTH or a colour/depth "
                    "folder), or use an RGB model"
                )
            return np.ascontiguousarray(arr[..., ::-1]), None, self.rig
        if self.channels == 3:
            return np.ascontiguousarray(arr[..., 2::-1]), None, self.rig
        depth = decode_depth(arr[..., 3], cfg.near_mm, cfg.far_mm)
        depth = np.nan_to_num(np.rint(depth), nan=0.0).astype(np.uint16)
        return to_network_order(arr), depth, self.rig

    # ---- stages 2-4 ---------------------------------------------------------------------------
    def __call__(self, frame: RGBDFrame | np.ndarray, frame_id: str | None = None) -> HarvestResult:
        t0 = time.perf_counter()
        x, depth, rig = self.prepare(frame)
        t1 = time.perf_counter()
        inputs = None
        if self.method.needs_frame:
            # registration maps depth into the colour camera; the colour image is unchanged
            color = frame.color if isinstance(frame, RGBDFrame) else None
            inputs = FrameInputs(color, depth, rig)
            pred = self.method.predict(self.model, x, self.imgsz, frame=inputs)
        else:
            pred = self.method.predict(self.model, x, self.imgsz)
        t2 = time.perf_counter()
        fid = frame_id if frame_id is not None else getattr(frame, "frame_id", "")
        result = self.postprocess(pred, depth, rig, x.shape[1], x.shape[0], fid, inputs)
        result.timings_ms = {
            "encode": (t1 - t0) * 1e3,
            "model": (t2 - t1) * 1e3,
            **result.timings_ms,
        }
        return result

    def perceive_batch(
        self, frames: list[RGBDFrame | np.ndarray], frame_ids: list[str | None] | None = None
    ) -> list[HarvestResult]:
        """Several frames, with one network call where the method allows it.

        The same results as ``[self(f) for f in frames]`` (up to the float noise of a batched
        convolution); methods that read the frame or run the network their own way (seed 001,
        002, 003: :attr:`Method.batches` is False) run frame by frame. ``timings_ms`` of each
        result carries an equal share of the batch's ``encode`` and ``model`` time.
        Measured in docs/benchmarks.md ("detect over a folder").
        """
        ids = list(frame_ids) if frame_ids is not None else [None] * len(frames)
        if len(ids) != len(frames):
            raise ShapeError(f"perceive_batch: {len(frames)} frames but {len(ids)} frame ids")
        if len(frames) <= 1 or not self.method.batches:
            return [self(f, frame_id=i) for f, i in zip(frames, ids, strict=True)]
        t0 = time.perf_counter()
        prepared = [self.prepare(f) for f in frames]
        t1 = time.perf_counter()
        preds = self.method.predict_batch(self.model, [p[0] for p in prepared], self.imgsz)
        t2 = time.perf_counter()
        share = {"encode": (t1 - t0) * 1e3 / len(frames), "model": (t2 - t1) * 1e3 / len(frames)}
        out = []
        for frame, fid, (x, depth, rig), pred in zip(frames, ids, prepared, preds, strict=True):
            fid = fid if fid is not None else getattr(frame, "frame_id", "")
            result = self.postprocess(pred, depth, rig, x.shape[1], x.shape[0], fid)
            result.timings_ms = {**share, **result.timings_ms}
            out.append(result)
        return out

    def postprocess(
        self,
        pred: Any,
        depth_mm: np.ndarray | None,
        rig: CameraRig | None,
        width: int,
        height: int,
        frame_id: str = "",
        inputs: FrameInputs | None = None,
    ) -> HarvestResult:
        """Ultralytics ``Results`` (+ registered depth, rig) -> :class:`HarvestResult`."""
        t0 = time.perf_counter()
        if rig is None and depth_mm is not None and not self._warned_no_rig:
            self._warned_no_rig = True
            warnings.warn(f"HarvestPerception: {NO_RIG_MESSAGE}", NoRigWarning, stacklevel=3)
        if self.method.needs_frame:
            out = self.method.postprocess(pred, frame=inputs or FrameInputs(None, depth_mm, rig))
        else:
            out = self.method.postprocess(pred)
        if out.points_xy.shape[1] != len(self.point_names):
            raise ShapeError(
                f"method {self.method.name!r} returned {out.points_xy.shape[1]} points per "
                f"target, but declares {len(self.point_names)} ({self.point_names})"
            )
        t1 = time.perf_counter()
        return self._spatial(out, depth_mm, rig, width, height, frame_id, t0, t1)

    def _spatial(
        self,
        out: MethodOutput,
        depth_mm: np.ndarray | None,
        rig: CameraRig | None,
        width: int,
        height: int,
        frame_id: str,
        t0: float,
        t1: float,
    ) -> HarvestResult:
        """Stage 4, the same for every method (see the module docstring)."""
        cfg = self.config
        n, p = out.points_xy.shape[:2]
        k = self._primary
        xy = out.points_xy
        has = np.isfinite(xy[..., 0])  # (N, P)
        depth = np.full((n, p), np.nan, np.float32)
        given = out.points_depth_m  # depths the method measured itself (NaN: measure here)
        xyz = np.full((n, p, 3), np.nan)
        if depth_mm is not None:
            for i in range(n):  # a handful of targets and points per frame, not pixels
                for j in np.flatnonzero(has[i]):
                    if given is not None and np.isfinite(given[i, j]):
                        depth[i, j] = given[i, j]
                    else:
                        depth[i, j] = point_depth_m(depth_mm, xy[i, j], cfg)
                if not has[i, k]:  # no primary point: the box depth, for the distance filter
                    depth[i, k] = box_depth_m(depth_mm, out.xyxy[i], cfg)
            if rig is not None:
                ok = has & np.isfinite(depth)
                if ok.any():
                    xyz[ok] = back_project(xy[ok] - 0.5, depth[ok], rig.color)
        pick = np.isin(out.class_id, self.pickable_ids)
        z_mm = depth[:, k] * 1000.0 if n else np.zeros(0)
        out_of_range = np.isfinite(z_mm) & ((z_mm < cfg.near_mm) | (z_mm > cfg.far_mm))
        keep = ~out_of_range & ~duplicates(xyz[:, k], out.confidence, pick, cfg.merge_radius_mm)
        xyz_base = np.full_like(xyz, np.nan)
        finite = np.isfinite(xyz[..., 0])
        if finite.any():
            xyz_base[finite] = transform_points(self.T_base_camera, xyz[finite])
        dist = np.linalg.norm(xyz[:, k], axis=1).astype(np.float32)
        sel = np.flatnonzero(keep)
        good = finite[:, k]
        if out.actionable is not None:
            good = good & out.actionable
        order = order_targets(
            (pick & good)[sel], xyz[sel, k], xyz_base[sel, k], xy[sel, k], cfg.ordering
        )
        kept = out.select(keep)
        custom = self.method.harvest_order(kept, (pick & good)[sel], xyz[sel, k])
        if custom is not None:
            order = np.asarray(custom, np.int64)
        t2 = time.perf_counter()
        return HarvestResult(
            kept.class_id,
            kept.confidence,
            kept.xyxy,
            kept.points_xy,
            kept.points_conf,
            depth[sel],
            xyz[sel],
            xyz_base[sel],
            dist[sel],
            order,
            point_names=self.point_names,
            primary_point=self.method.primary_point,
            attributes=kept.attributes,
            names=self.names,
            pickable_ids=self.pickable_ids,
            frame_id=frame_id,
            model=self.model_name,
            method=self.method.name,
            image_size=(width, height),
            counts=self.method.final_counts(kept),
            clusters=_remap_clusters(kept.clusters, sel),
            dropped_out_of_range=int(out_of_range.sum()),
            timings_ms={"post": (t1 - t0) * 1e3, "3d": (t2 - t1) * 1e3},
        )


def _remap_clusters(clusters: list[dict[str, Any]], sel: np.ndarray) -> list[dict[str, Any]]:
    """Clusters over detection indices -> over the kept targets' indices (dropped ones leave)."""
    if not clusters:
        return []
    new_index = {int(old): new for new, old in enumerate(sel)}
    out = []
    for c in clusters:
        members = [new_index[m] for m in c.get("members", []) if m in new_index]
        out.append({**c, "members": members})
    return out
