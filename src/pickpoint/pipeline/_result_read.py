"""Readers of ``harvest_result`` documents, value by value, and the v1 migration.

Each reader refuses a wrong type or range with a :class:`FileFormatError` naming the field (and
target index) the way the document does: ``targets[2].points['cut'].xy[0]``. Used by
:mod:`pickpoint.pipeline.result_json`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError
from pickpoint.pipeline._result_checks import F32_MAX, INT_MAX

__all__ = ["from_v1"]


# ---- values --------------------------------------------------------------------------
def show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def bad(where: str, expected: str, got: Any) -> FileFormatError:
    return FileFormatError(
        f"harvest result: {where} must be {expected}, got {show(got)} ({type(got).__name__})"
    )


def require(data: dict[str, Any], key: str, where: str = "") -> Any:
    if key not in data:
        if where:
            raise FileFormatError(f"harvest result: {where} has no field {key!r}")
        raise FileFormatError(f"harvest result: missing field {key!r}")
    return data[key]


def refuse_constant(token: str) -> Any:
    raise ValueError(f"non-standard JSON constant {token} (non-finite numbers are written null)")


def read_int(v: Any, where: str, lo: int = -1, hi: int = INT_MAX) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise bad(where, f"an integer in [{lo}, {hi}]", v)
    return int(v)


def read_float(v: Any, where: str, f32: bool, lo: float | None = None,
                hi: float | None = None) -> float:  # fmt: skip
    """A finite number (in [lo, hi]), or ``None`` -> NaN (how :func:`to_dict` writes NaN)."""
    if v is None:
        return float("nan")
    if not isinstance(v, bool) and isinstance(v, int | float):
        try:
            f = float(v)
        except OverflowError:
            f = float("inf")
        if (
            np.isfinite(f)
            and (not f32 or abs(f) <= F32_MAX)
            and (lo is None or f >= lo)
            and (hi is None or f <= hi)
        ):
            return f
    span = "" if lo is None else f" in [{lo}, {hi}]" if hi is not None else f" >= {lo}"
    expected = f"a finite number{span} or null" + (" (float32 range)" if f32 else "")
    raise bad(where, expected, v)


def read_list(v: Any, where: str, width: int, f32: bool) -> list[float]:
    if not isinstance(v, list) or len(v) != width:
        raise bad(where, f"a list of {width} numbers (null for missing)", v)
    return [read_float(x, f"{where}[{k}]", f32) for k, x in enumerate(v)]


def read_vector(v: Any, where: str, width: int, f32: bool) -> list[float]:
    """``null`` (all missing) or a list of ``width`` numbers / nulls."""
    if v is None:
        return [float("nan")] * width
    if not isinstance(v, list) or len(v) != width:
        raise bad(where, f"null or a list of {width} numbers (null for missing)", v)
    return [read_float(x, f"{where}[{k}]", f32) for k, x in enumerate(v)]


def read_names(names: Any) -> dict[int, str]:
    """``names``: a mapping of class id (an integer, or its decimal text as JSON keys are)
    to class name."""
    if not isinstance(names, dict):
        raise bad("names", "a mapping of class id to class name", names)
    out: dict[int, str] = {}
    for k, v in names.items():
        key = k
        if isinstance(k, str) and k.isascii() and k.isdigit():
            key = int(k)
        key = read_int(key, f"names key {k!r}", 0)
        if not isinstance(v, str):
            raise bad(f"names[{k!r}]", "a class name (text)", v)
        if key in out:
            raise FileFormatError(f"harvest result: class id {key} appears twice in names")
        out[key] = v
    return out


def read_strings(v: Any, where: str) -> list[str]:
    if not isinstance(v, list):
        raise bad(where, "a list of strings", v)
    for k, s in enumerate(v):
        if not isinstance(s, str):
            raise bad(f"{where}[{k}]", "a string", s)
    return v


def read_frame_common(data: dict[str, Any]) -> dict[str, Any]:
    """Frame fields v1 and v2 share: pickable_ids, image_size, frame_id, model,
    dropped_out_of_range, timings_ms."""
    pickable_ids = require(data, "pickable_ids")
    if not isinstance(pickable_ids, list):
        raise bad("pickable_ids", "a list of class ids", pickable_ids)
    size = require(data, "image_size")
    if not isinstance(size, list) or len(size) != 2:
        raise bad("image_size", "[width, height]", size)
    size = [read_int(v, f"image_size[{k}]", 0) for k, v in enumerate(size)]
    for key in ("frame_id", "model"):
        if not isinstance(data.get(key, ""), str):
            raise bad(key, "a string", data[key])
    timings = data.get("timings_ms", {})
    if not isinstance(timings, dict):
        raise bad("timings_ms", "a mapping of stage: milliseconds", timings)
    return dict(
        pickable_ids=tuple(read_int(v, f"pickable_ids[{k}]", 0)
                           for k, v in enumerate(pickable_ids)),
        image_size=(size[0], size[1]),
        frame_id=data.get("frame_id", ""),
        model=data.get("model", ""),
        dropped_out_of_range=read_int(data.get("dropped_out_of_range", 0),
                                       "dropped_out_of_range", 0),
        timings_ms={k: read_float(v, f"timings_ms[{k!r}]", False) for k, v in timings.items()},
    )  # fmt: skip


def check_order(order: list[int]) -> None:
    ranked = [o for o in order if o >= 0]
    if sorted(ranked) != list(range(len(ranked))):
        raise FileFormatError(
            "harvest result: targets[*].order must number the ordered targets 0..k-1 "
            f"(-1 for the others), got {show(order)}"
        )


def check_pickable(result: Any, targets: list[dict[str, Any]]) -> None:
    for i, t in enumerate(targets):
        if "pickable" in t and t["pickable"] is not bool(result.pickable[i]):
            raise bad(
                f"targets[{i}].pickable",
                f"{bool(result.pickable[i])} (class {int(result.class_id[i])} and pickable_ids "
                f"{list(result.pickable_ids)})",
                t["pickable"],
            )


# ---- v1 ---------------------------------------------------------------------------------------
_V1_FIELDS: dict[str, tuple[tuple[int, ...], Any]] = {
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


def _read_v1_field(v: Any, where: str, tail: tuple[int, ...], dtype: Any) -> Any:
    if dtype is np.int64:
        return read_int(v, where, 0 if where.endswith("class_id") else -1)
    if not tail:
        return read_float(v, where, dtype is np.float32)
    return read_list(v, where, tail[0], dtype is np.float32)


def from_v1(cls: Any, data: dict[str, Any]) -> Any:
    """A ``pickpoint.harvest_result/1`` document (one picking point per target, fields
    ``pick_xy``, ``pick_confidence``, ``depth_m``, ``xyz_camera``, ``xyz_base``) as a v2
    result: the point is ``cut``, the primary point; the method ``starbl`` (seed 000, the only
    method v1 had). Unknown fields are ignored, as the v1 reader did."""
    names = read_names(require(data, "names"))
    targets = require(data, "targets")
    if not isinstance(targets, list):
        raise bad("targets", "a list of targets", targets)
    n = len(targets)
    cols: dict[str, list] = {name: [] for name in _V1_FIELDS}
    for i, t in enumerate(targets):
        where = f"targets[{i}]"
        if not isinstance(t, dict):
            raise bad(where, "a mapping of target fields", t)
        for name, (tail, dtype) in _V1_FIELDS.items():
            value = require(t, name, where)
            cols[name].append(_read_v1_field(value, f"{where}.{name}", tail, dtype))
        cid = cols["class_id"][-1]
        if cid not in names:
            raise FileFormatError(f"harvest result: {where}.class_id {cid} is not a key of names "
                                  f"({sorted(names)})")  # fmt: skip
        if "class_name" in t and t["class_name"] != names[cid]:
            raise bad(f"{where}.class_name", f"{names[cid]!r} (names[{cid}])", t["class_name"])
    check_order(cols["order"])
    arrays = {
        name: np.asarray(cols[name], dtype=dtype).reshape((n, *tail))
        for name, (tail, dtype) in _V1_FIELDS.items()
    }
    result = cls.from_single_point(
        **arrays, point_name="cut", names=names, method="starbl", **read_frame_common(data)
    )
    check_pickable(result, targets)
    return result
