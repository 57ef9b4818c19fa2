"""``HarvestResult``: what the perception stack tells the robot about one frame.

Modelled on ``supervision.KeyPoints`` / ``Detections``: one dataclass of typed, per-target NumPy
arrays, validated in ``__post_init__``, with adapters as class methods and a versioned JSON form.

Conventions: image coordinates are continuous pixels with the origin at the top-left *corner*
of the image (as Ultralytics, COCO and supervision use; the centre of pixel (i, j) is
(i + 0.5, j + 0.5)); 3D points in metres; the camera optical frame has x right, y down,
z forward; ``xyz_base`` is ``T_base_camera @ xyz_camera``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError, ShapeError

__all__ = ["SCHEMA", "HarvestResult"]

#: JSON schema identifier; bump the number on any incompatible change.
SCHEMA = "pickpoint.harvest_result/1"

_FIELDS: dict[str, tuple[tuple[int, ...], Any]] = {
    "class_id": ((), np.int64),
    "confidence": ((), np.float32),
    "xyxy": ((4,), np.float32),
    "pick_xy": ((2,), np.float32),
    "pick_confidence": ((), np.float32),
    "depth_m": ((), np.float32),
    "xyz_camera": ((3,), np.float64),
    "xyz_base": ((3,), np.float64),
    "distance_m": ((), np.float32),
    "order": ((), np.int64),
}


def _empty(tail: tuple[int, ...], dtype) -> np.ndarray:
    return np.zeros((0, *tail), dtype=dtype)


@dataclass
class HarvestResult:
    """Harvest targets found in one frame.

    Per-target arrays (N targets):
        class_id: (N,) int64 model class ids; ``names`` maps them to text.
        confidence: (N,) float32 detection confidence.
        xyxy: (N, 4) float32 box, pixels.
        pick_xy: (N, 2) float32 picking point, pixels; NaN for targets without one
            (non-pickable bunches, seed 000 §2.1.3).
        pick_confidence: (N,) float32 keypoint confidence (NaN without a point).
        depth_m: (N,) float32 robust depth (seed 002 §2.2.4): near the picking point for
            pickable targets, of the box for the others; NaN without valid depth.
        xyz_camera: (N, 3) float64 picking point in the camera optical frame, metres (NaN).
        xyz_base: (N, 3) float64 the same point in the robot base frame, metres (NaN).
        distance_m: (N,) float32 camera-to-point distance, metres (NaN).
        order: (N,) int64 harvest order 0, 1, ... among pickable targets with a 3D point;
            -1 for all others.

    Frame-level:
        frame_id, model: identifiers; names: class id -> name; pickable_ids: which class ids
        are pickable; dropped_out_of_range: targets removed by the working-distance filter;
        image_size: (width, height); timings_ms: stage -> milliseconds.

    Example:
        >>> r = HarvestResult.empty(names={0: "pickable", 1: "non-pickable"})
        >>> len(r), r.to_dict()["schema"]
        (0, 'pickpoint.harvest_result/1')
    """

    class_id: np.ndarray
    confidence: np.ndarray
    xyxy: np.ndarray
    pick_xy: np.ndarray
    pick_confidence: np.ndarray
    depth_m: np.ndarray
    xyz_camera: np.ndarray
    xyz_base: np.ndarray
    distance_m: np.ndarray
    order: np.ndarray
    names: dict[int, str] = field(default_factory=dict)
    pickable_ids: tuple[int, ...] = (0,)
    frame_id: str = ""
    model: str = ""
    image_size: tuple[int, int] = (0, 0)
    dropped_out_of_range: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = None
        for name, (tail, dtype) in _FIELDS.items():
            arr = np.asarray(getattr(self, name), dtype=dtype)
            if arr.size == 0:
                arr = arr.reshape((0, *tail))
            if arr.shape[1:] != tail:
                raise ShapeError(
                    f"HarvestResult.{name} must have shape (N, *{tail}), got {arr.shape}"
                )
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ShapeError(
                    f"HarvestResult.{name} has {arr.shape[0]} rows, expected {n} (class_id)"
                )
            setattr(self, name, arr)
        self.names = {int(k): str(v) for k, v in self.names.items()}
        self.pickable_ids = tuple(int(c) for c in self.pickable_ids)
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        ordered = np.sort(self.order[self.order >= 0])
        if not np.array_equal(ordered, np.arange(ordered.size)):
            raise ShapeError(f"HarvestResult.order must number targets 0..k-1, got {self.order}")

    def __len__(self) -> int:
        return int(self.class_id.shape[0])

    @classmethod
    def empty(cls, **frame_fields: Any) -> HarvestResult:
        """A result with no targets (a valid answer, not an error)."""
        arrays = {name: _empty(tail, dtype) for name, (tail, dtype) in _FIELDS.items()}
        return cls(**arrays, **frame_fields)

    @property
    def pickable(self) -> np.ndarray:
        """(N,) bool, True for targets of a pickable class."""
        return np.isin(self.class_id, self.pickable_ids)

    @property
    def harvest_sequence(self) -> np.ndarray:
        """Indices of the targets in harvest order (first to pick first)."""
        idx = np.flatnonzero(self.order >= 0)
        return idx[np.argsort(self.order[idx])]

    def class_names(self) -> list[str]:
        return [self.names.get(int(c), str(int(c))) for c in self.class_id]

    # ---- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict; NaN becomes ``null``."""

        def clean(a: np.ndarray) -> list:
            obj = a.astype(object)
            obj[np.isnan(a.astype(np.float64))] = None
            return obj.tolist()

        targets = []
        names = self.class_names()
        for i in range(len(self)):
            targets.append(
                {
                    "class_id": int(self.class_id[i]),
                    "class_name": names[i],
                    "pickable": bool(self.pickable[i]),
                    "confidence": float(self.confidence[i]),
                    "xyxy": self.xyxy[i].astype(float).tolist(),
                    "pick_xy": clean(self.pick_xy[i].astype(np.float64)),
                    "pick_confidence": clean(self.pick_confidence[i : i + 1].astype(float))[0],
                    "depth_m": clean(self.depth_m[i : i + 1].astype(float))[0],
                    "xyz_camera": clean(self.xyz_camera[i]),
                    "xyz_base": clean(self.xyz_base[i]),
                    "distance_m": clean(self.distance_m[i : i + 1].astype(float))[0],
                    "order": int(self.order[i]),
                }
            )
        return {
            "schema": SCHEMA,
            "frame_id": self.frame_id,
            "model": self.model,
            "image_size": list(self.image_size),
            "names": {str(k): v for k, v in self.names.items()},
            "pickable_ids": list(self.pickable_ids),
            "dropped_out_of_range": int(self.dropped_out_of_range),
            "timings_ms": {k: float(v) for k, v in self.timings_ms.items()},
            "conventions": {
                "xy": "pixels, origin at the image's top-left corner",
                "xyz": "metres; camera optical frame x right, y down, z forward",
            },
            "targets": targets,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HarvestResult:
        """Inverse of :meth:`to_dict`; refuses other schema versions."""
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            got = data.get("schema") if isinstance(data, dict) else type(data).__name__
            raise FileFormatError(f"not a {SCHEMA} document (schema: {got!r})")
        t = data.get("targets", [])

        def col(key: str, tail: tuple[int, ...], dtype) -> np.ndarray:
            if not t:
                return _empty(tail, dtype)
            vals = []
            for x in t:
                cells = np.atleast_1d(np.array(x[key], dtype=object))
                vals.append([np.nan if v is None else v for v in cells])
            return np.asarray(vals, dtype=np.float64).reshape((len(t), *tail)).astype(dtype)

        arrays = {name: col(name, tail, dtype) for name, (tail, dtype) in _FIELDS.items()}
        return cls(
            **arrays,
            names={int(k): v for k, v in data.get("names", {}).items()},
            pickable_ids=tuple(data.get("pickable_ids", (0,))),
            frame_id=data.get("frame_id", ""),
            model=data.get("model", ""),
            image_size=tuple(data.get("image_size", (0, 0))),
            dropped_out_of_range=int(data.get("dropped_out_of_range", 0)),
            timings_ms=dict(data.get("timings_ms", {})),
        )

    def to_json(self, path: str | Path | None = None, indent: int | None = 2) -> str:
        text = json.dumps(self.to_dict(), indent=indent)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> HarvestResult:
        p = Path(text_or_path) if not str(text_or_path).lstrip().startswith("{") else None
        try:
            text = p.read_text() if p is not None else str(text_or_path)
            data = json.loads(text)
        except (OSError, ValueError) as exc:
            raise FileFormatError(
                f"{p or 'JSON text'}: cannot read harvest result ({exc})"
            ) from exc
        return cls.from_dict(data)

    # ---- adapters ------------------------------------------------------------------------
    def to_supervision(self):
        """``(supervision.Detections, supervision.KeyPoints)``; needs the package supervision."""
        try:
            import supervision as sv
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise ImportError("to_supervision() needs the optional package 'supervision'") from exc
        det = sv.Detections(
            xyxy=self.xyxy.astype(np.float32),
            confidence=self.confidence,
            class_id=self.class_id.astype(int),
            data={"class_name": np.array(self.class_names()), "order": self.order},
        )
        kp = sv.KeyPoints(
            xy=self.pick_xy[:, None, :].astype(np.float32),
            confidence=self.pick_confidence[:, None],
            class_id=self.class_id.astype(int),
        )
        return det, kp
