"""``HarvestPerception``: one RGB-D frame in, harvest targets in robot coordinates out.

Stages (each timed in ``HarvestResult.timings_ms``):

1. ``encode``: register depth to colour and build the network input exactly as the training
   dataloader sees it (seed 000 §2.2.1 fusion, B, G, R, D order; see docs/decisions.md);
2. ``model``: Ultralytics ``predict`` (NMS included) of the pose model;
3. ``post``: classes, pickable / non-pickable split, picking points;
4. ``3d``: robust depth near the point (seed 002 §2.2.4), back-projection, ``T_base_camera``,
   working-distance filter (seed 000 §2.1.3) and harvest order.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pickpoint.errors import CalibrationError, ConfigError, PickpointError, ShapeError
from pickpoint.pipeline.config import PerceptionConfig
from pickpoint.pipeline.ordering import order_targets
from pickpoint.pipeline.result import HarvestResult
from pickpoint.rgbd.camera import CameraRig
from pickpoint.rgbd.encode import decode_depth, encode_depth, to_network_order
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.geometry import back_project, box_depth, surface_depth, transform_points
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


def _load_model(model: Any, trust_checkpoint: bool = False) -> tuple[Any, str]:
    if isinstance(model, str | Path):
        from pickpoint.models import PickpointYOLO

        text = str(model)
        if text == "default":
            from pickpoint.pipeline.weights import default_weights

            text = str(default_weights())
        yolo = PickpointYOLO(text, trust_checkpoint=trust_checkpoint)
        return yolo, Path(text).stem if text.endswith(".pt") else text
    name = getattr(model, "model_name", None) or type(model).__name__
    return model, Path(str(name)).stem


def _duplicates(
    xyz: np.ndarray, conf: np.ndarray, pickable: np.ndarray, radius_mm: float | None
) -> np.ndarray:
    """(N,) bool: pickable targets whose picking point lies within ``radius_mm`` of a more
    confident pickable target's point - the same bunch detected twice with boxes that NMS
    (IoU 0.7) kept apart. Only targets with a 3D point take part."""
    dup = np.zeros(xyz.shape[0], dtype=bool)
    if radius_mm is None:
        return dup
    idx = np.flatnonzero(pickable & np.isfinite(xyz[:, 0]))
    idx = idx[np.argsort(-conf[idx], kind="stable")]
    kept: list[int] = []
    for i in idx:  # a handful of targets per frame
        if kept and np.min(np.linalg.norm(xyz[kept] - xyz[i], axis=1)) * 1000.0 < radius_mm:
            dup[i] = True
        else:
            kept.append(i)
    return dup


def _train_imgsz(model: Any) -> int:
    ckpt = getattr(model, "ckpt", None) or {}
    args = ckpt.get("train_args", {}) if isinstance(ckpt, dict) else {}
    size = args.get("imgsz", 640) if isinstance(args, dict) else 640
    return int(size[0] if isinstance(size, list | tuple) else size)


class HarvestPerception:
    """The per-frame perception call of a harvesting robot.

    Args:
        model: an Ultralytics ``YOLO`` pose model, a checkpoint path, a packaged model name, or
            ``"default"`` for the shipped synthetic-data StarBL-YOLO.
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
    ) -> None:
        self.config = config or PerceptionConfig()
        self.model, self.model_name = _load_model(model, trust_checkpoint)
        self.channels = model_channels(self.model)
        if self.channels not in (3, 4):
            raise ConfigError(
                f"model {self.model_name} takes {self.channels} channels; need 3 or 4"
            )
        self.names = {int(k): str(v) for k, v in self.model.names.items()}
        unknown = set(self.config.pickable_names) - set(self.names.values())
        if unknown:
            raise ConfigError(
                f"pickable_names {sorted(unknown)} are not classes of {self.model_name} "
                f"({sorted(self.names.values())})"
            )
        self.pickable_ids = tuple(
            k for k, v in self.names.items() if v in self.config.pickable_names
        )
        self.imgsz = self.config.imgsz or _train_imgsz(self.model)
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

        ``frame`` is an :class:`RGBDFrame`, an (H, W, 3) RGB image (RGB models only) or an
        (H, W, 4) fused R, G, B, D image (depth decoded from its 8-bit code for 3D).
        """
        if isinstance(frame, RGBDFrame):
            rig = self._frame_rig(frame)
            if rig is not None and frame.rig is None:
                frame = RGBDFrame(frame.color, frame.depth, rig, frame.frame_id)
            frame = frame.registered()
            depth = frame.depth
            if self.channels == 4:  # R, G, B -> B, G, R, D as the dataloader reads our PNGs
                x = cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGRA)
                x[..., 3] = encode_depth(depth, self.config.near_mm, self.config.far_mm)
            else:
                x = cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR)
            return x, depth, rig
        arr = np.asarray(frame)
        if arr.ndim != 3 or arr.shape[2] not in (3, 4) or arr.dtype != np.uint8:
            raise ShapeError(
                "frame must be an RGBDFrame or an (H, W, 3|4) uint8 image, "
                f"got {arr.shape} {arr.dtype}"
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
        depth = decode_depth(arr[..., 3], self.config.near_mm, self.config.far_mm)
        depth = np.nan_to_num(np.rint(depth), nan=0.0).astype(np.uint16)
        return to_network_order(arr), depth, self.rig

    # ---- stages 2-4 ---------------------------------------------------------------------------
    def __call__(self, frame: RGBDFrame | np.ndarray, frame_id: str | None = None) -> HarvestResult:
        t0 = time.perf_counter()
        x, depth, rig = self.prepare(frame)
        t1 = time.perf_counter()
        cfg = self.config
        pred = self.model.predict(
            x, imgsz=self.imgsz, conf=cfg.conf, iou=cfg.iou, device=cfg.device, verbose=False
        )[0]
        t2 = time.perf_counter()
        fid = frame_id if frame_id is not None else getattr(frame, "frame_id", "")
        result = self.postprocess(pred, depth, rig, x.shape[1], x.shape[0], fid)
        result.timings_ms = {
            "encode": (t1 - t0) * 1e3,
            "model": (t2 - t1) * 1e3,
            **result.timings_ms,
        }
        return result

    def postprocess(
        self,
        pred: Any,
        depth_mm: np.ndarray | None,
        rig: CameraRig | None,
        width: int,
        height: int,
        frame_id: str = "",
    ) -> HarvestResult:
        """Ultralytics ``Results`` (+ registered depth, rig) -> :class:`HarvestResult`."""
        t0 = time.perf_counter()
        if rig is None and depth_mm is not None and not self._warned_no_rig:
            self._warned_no_rig = True
            warnings.warn(f"HarvestPerception: {NO_RIG_MESSAGE}", NoRigWarning, stacklevel=3)
        cfg = self.config
        boxes = pred.boxes
        n = 0 if boxes is None else len(boxes)
        frame_fields = dict(
            names=self.names,
            pickable_ids=self.pickable_ids,
            frame_id=frame_id,
            model=self.model_name,
            image_size=(width, height),
        )
        if n == 0:
            res = HarvestResult.empty(**frame_fields)
            res.timings_ms = {"post": (time.perf_counter() - t0) * 1e3, "3d": 0.0}
            return res
        xyxy = boxes.xyxy.cpu().numpy().astype(np.float32)
        cls = boxes.cls.cpu().numpy().astype(np.int64)
        conf = boxes.conf.cpu().numpy().astype(np.float32)
        pick = np.isin(cls, self.pickable_ids)
        pick_xy = np.full((n, 2), np.nan, np.float32)
        pick_conf = np.full(n, np.nan, np.float32)
        kps = getattr(pred, "keypoints", None)
        if kps is not None and kps.xy is not None and kps.xy.shape[1] > 0:
            kxy = kps.xy[:, 0].cpu().numpy()
            kc = kps.conf[:, 0].cpu().numpy() if kps.conf is not None else np.ones(n)
            has = pick & (kc >= cfg.keypoint_conf)
            pick_xy[has] = kxy[has]
            pick_conf[has] = kc[has]
        t1 = time.perf_counter()

        depth_m = np.full(n, np.nan, np.float32)
        xyz = np.full((n, 3), np.nan)
        if depth_mm is not None:
            w = cfg.depth_window_px
            for i in range(n):  # N targets per frame (a handful), not pixels
                if np.isfinite(pick_xy[i, 0]):
                    u, v = pick_xy[i] - 0.5  # corner-origin -> pixel-centre coordinates
                    z = float("nan")
                    # A thin stalk often has no reading at all (ToF edge and flying-pixel
                    # dropout, background beyond range): widen the window up to 4x first.
                    for r in (w, 2 * w, 4 * w)[: cfg.depth_window_growth]:
                        win = [u - r, v - r, u + r + 1, v + r + 1]
                        if cfg.surface_margin_mm is None:
                            z = box_depth(depth_mm, win, cfg.depth_percentile, near_mm=1)
                        else:
                            z = surface_depth(
                                depth_mm, win, cfg.depth_percentile, cfg.surface_margin_mm
                            )
                        if np.isfinite(z):
                            break
                else:
                    z = box_depth(depth_mm, xyxy[i], cfg.box_depth_percentile, near_mm=1)
                depth_m[i] = z / 1000.0
            if rig is not None:
                ok = np.isfinite(pick_xy[:, 0]) & np.isfinite(depth_m)
                if ok.any():
                    xyz[ok] = back_project(pick_xy[ok] - 0.5, depth_m[ok], rig.color)
        z_mm = depth_m * 1000.0
        out_of_range = np.isfinite(z_mm) & ((z_mm < cfg.near_mm) | (z_mm > cfg.far_mm))
        keep = ~out_of_range & ~_duplicates(xyz, conf, pick, cfg.merge_radius_mm)
        xyz_base = np.full_like(xyz, np.nan)
        good = np.isfinite(xyz[:, 0])
        if good.any():
            xyz_base[good] = transform_points(self.T_base_camera, xyz[good])
        dist = np.linalg.norm(xyz, axis=1).astype(np.float32)
        sel = np.flatnonzero(keep)
        order = order_targets(
            (pick & good)[sel], xyz[sel], xyz_base[sel], pick_xy[sel], cfg.ordering
        )
        t2 = time.perf_counter()
        return HarvestResult(
            cls[sel],
            conf[sel],
            xyxy[sel],
            pick_xy[sel],
            pick_conf[sel],
            depth_m[sel],
            xyz[sel],
            xyz_base[sel],
            dist[sel],
            order,
            dropped_out_of_range=int(out_of_range.sum()),
            timings_ms={"post": (t1 - t0) * 1e3, "3d": (t2 - t1) * 1e3},
            **frame_fields,
        )
