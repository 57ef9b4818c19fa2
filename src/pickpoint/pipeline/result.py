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


_INT_MAX = 2**31 - 1  # class ids, harvest ranks, sizes: anything larger is not a real value
_F32_MAX = float(np.finfo(np.float32).max)


def _finite_or_none(v: Any) -> float | None:
    f = float(v)
    return f if np.isfinite(f) else None


def _finite_list(a: np.ndarray) -> list[float | None]:
    return [_finite_or_none(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def _show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bad(where: str, expected: str, got: Any) -> FileFormatError:
    return FileFormatError(
        f"harvest result: {where} must be {expected}, got {_show(got)} ({type(got).__name__})"
    )


def _require(data: dict[str, Any], key: str) -> Any:
    if key not in data:
        raise FileFormatError(f"harvest result: missing field {key!r}")
    return data[key]


def _refuse_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON constant {token} (non-finite numbers are written null)")


def _read_int(v: Any, where: str, lo: int = -1) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= _INT_MAX:
        raise _bad(where, f"an integer in [{lo}, {_INT_MAX}]", v)
    return int(v)


def _read_float(v: Any, where: str, f32: bool) -> float:
    """A finite number, or ``None`` -> NaN (how :meth:`HarvestResult.to_dict` writes NaN)."""
    if v is None:
        return float("nan")
    if not isinstance(v, bool) and isinstance(v, int | float):
        try:
            f = float(v)
        except OverflowError:
            f = float("inf")
        if np.isfinite(f) and (not f32 or abs(f) <= _F32_MAX):
            return f
    expected = "a finite number or null" + (" (float32 range)" if f32 else "")
    raise _bad(where, expected, v)


def _read_field(v: Any, where: str, tail: tuple[int, ...], dtype: Any) -> Any:
    """One target field of :data:`_FIELDS`: an integer, a number or a list of ``tail[0]``."""
    if dtype is np.int64:
        return _read_int(v, where, 0 if where.endswith("class_id") else -1)
    f32 = dtype is np.float32
    if not tail:
        return _read_float(v, where, f32)
    if not isinstance(v, list) or len(v) != tail[0]:
        raise _bad(where, f"a list of {tail[0]} numbers (null for missing)", v)
    return [_read_float(x, f"{where}[{k}]", f32) for k, x in enumerate(v)]


def _read_names(names: Any) -> dict[int, str]:
    """``names``: a mapping of class id (an integer, or its decimal text as JSON keys are)
    to class name."""
    if not isinstance(names, dict):
        raise _bad("names", "a mapping of class id to class name", names)
    out: dict[int, str] = {}
    for k, v in names.items():
        key = k
        if isinstance(k, str) and k.isascii() and k.isdigit():
            key = int(k)
        key = _read_int(key, f"names key {k!r}", 0)
        if not isinstance(v, str):
            raise _bad(f"names[{k!r}]", "a class name (text)", v)
        if key in out:
            raise FileFormatError(f"harvest result: class id {key} appears twice in names")
        out[key] = v
    return out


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
        """JSON-ready dict; every non-finite number (NaN, inf) becomes ``null``, so the
        document is strict JSON (no ``NaN`` / ``Infinity`` tokens)."""
        targets = []
        names = self.class_names()
        for i in range(len(self)):
            targets.append(
                {
                    "class_id": int(self.class_id[i]),
                    "class_name": names[i],
                    "pickable": bool(self.pickable[i]),
                    "confidence": _finite_or_none(self.confidence[i]),
                    "xyxy": _finite_list(self.xyxy[i]),
                    "pick_xy": _finite_list(self.pick_xy[i]),
                    "pick_confidence": _finite_or_none(self.pick_confidence[i]),
                    "depth_m": _finite_or_none(self.depth_m[i]),
                    "xyz_camera": _finite_list(self.xyz_camera[i]),
                    "xyz_base": _finite_list(self.xyz_base[i]),
                    "distance_m": _finite_or_none(self.distance_m[i]),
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
            "timings_ms": {k: _finite_or_none(v) for k, v in self.timings_ms.items()},
            "conventions": {
                "xy": "pixels, origin at the image's top-left corner",
                "xyz": "metres; camera optical frame x right, y down, z forward",
            },
            "targets": targets,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HarvestResult:
        """Inverse of :meth:`to_dict`, validating the document on the way.

        Refuses other schema versions, missing or wrong-typed fields, class ids that are not
        integers or not keys of ``names``, and a harvest ``order`` that is not 0..k-1, with a
        :class:`FileFormatError` naming the field (and the target index). Required: ``schema``,
        ``names``, ``pickable_ids``, ``image_size`` and ``targets`` with every per-target field
        (``class_name`` and ``pickable``, derived, are checked when present); optional:
        ``frame_id``, ``model``, ``dropped_out_of_range``, ``timings_ms``. ``null`` stands for
        NaN in float fields.
        """
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            got = data.get("schema") if isinstance(data, dict) else type(data).__name__
            raise FileFormatError(f"not a {SCHEMA} document (schema: {_show(got)})")
        names = _read_names(_require(data, "names"))
        targets = _require(data, "targets")
        if not isinstance(targets, list):
            raise _bad("targets", "a list of targets", targets)
        n = len(targets)
        cols: dict[str, list] = {name: [] for name in _FIELDS}
        for i, t in enumerate(targets):
            where = f"targets[{i}]"
            if not isinstance(t, dict):
                raise _bad(where, "a mapping of target fields", t)
            for name, (tail, dtype) in _FIELDS.items():
                if name not in t:
                    raise FileFormatError(f"harvest result: {where} has no field {name!r}")
                cols[name].append(_read_field(t[name], f"{where}.{name}", tail, dtype))
            cid = cols["class_id"][-1]
            if cid not in names:
                raise FileFormatError(
                    f"harvest result: {where}.class_id {cid} is not a key of names "
                    f"({sorted(names)})"
                )
            if "class_name" in t and t["class_name"] != names[cid]:
                raise _bad(f"{where}.class_name", f"{names[cid]!r} (names[{cid}])", t["class_name"])
        order = [o for o in cols["order"] if o >= 0]
        if sorted(order) != list(range(len(order))):
            raise FileFormatError(
                "harvest result: targets[*].order must number the ordered targets 0..k-1 "
                f"(-1 for the others), got {_show(cols['order'])}"
            )
        arrays = {
            name: np.asarray(cols[name], dtype=dtype).reshape((n, *tail))
            if n
            else _empty(tail, dtype)
            for name, (tail, dtype) in _FIELDS.items()
        }
        pickable_ids = _require(data, "pickable_ids")
        if not isinstance(pickable_ids, list):
            raise _bad("pickable_ids", "a list of class ids", pickable_ids)
        pickable_ids = [_read_int(v, f"pickable_ids[{k}]", 0) for k, v in enumerate(pickable_ids)]
        size = _require(data, "image_size")
        if not isinstance(size, list) or len(size) != 2:
            raise _bad("image_size", "[width, height]", size)
        size = [_read_int(v, f"image_size[{k}]", 0) for k, v in enumerate(size)]
        for key in ("frame_id", "model"):
            if not isinstance(data.get(key, ""), str):
                raise _bad(key, "a string", data[key])
        timings = data.get("timings_ms", {})
        if not isinstance(timings, dict):
            raise _bad("timings_ms", "a mapping of stage: milliseconds", timings)
        timings = {k: _read_float(v, f"timings_ms[{k!r}]", False) for k, v in timings.items()}
        result = cls(
            **arrays,
            names=names,
            pickable_ids=tuple(pickable_ids),
            frame_id=data.get("frame_id", ""),
            model=data.get("model", ""),
            image_size=(size[0], size[1]),
            dropped_out_of_range=_read_int(data.get("dropped_out_of_range", 0),
                                           "dropped_out_of_range", 0),
            timings_ms=timings,
        )  # fmt: skip
        for i, t in enumerate(targets):
            if "pickable" in t and t["pickable"] is not bool(result.pickable[i]):
                raise _bad(
                    f"targets[{i}].pickable",
                    f"{bool(result.pickable[i])} (class {cols['class_id'][i]} and pickable_ids "
                    f"{list(result.pickable_ids)})",
                    t["pickable"],
                )
        return result

    def to_json(self, path: str | Path | None = None, indent: int | None = 2) -> str:
        """The :meth:`to_dict` document as strict JSON text (written to ``path`` if given)."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            Path(path).write_text(text)
        return text

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> HarvestResult:
        """Read a result from JSON text (a ``str`` starting with ``{``) or a file path.

        Non-standard JSON (``NaN``, ``Infinity``) and every defect :meth:`from_dict` refuses
        raise :class:`FileFormatError` naming the file.
        """
        is_text = isinstance(text_or_path, str) and text_or_path.lstrip()[:1] in ("{", "[")
        p = None if is_text else Path(text_or_path)
        where = str(p) if p is not None else "JSON text"
        try:
            text = p.read_text(encoding="utf-8") if p is not None else str(text_or_path)
            data = json.loads(text, parse_constant=_refuse_constant)
        except (OSError, ValueError, RecursionError) as exc:
            raise FileFormatError(f"{where}: cannot read harvest result ({exc})") from None
        try:
            return cls.from_dict(data)
        except FileFormatError as exc:
            raise FileFormatError(f"{where}: {exc}") from None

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
