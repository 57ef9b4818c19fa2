"""The JSON form of :class:`~pickpoint.pipeline.result.HarvestResult`, ``harvest_result/2``.

Layout (JSON Schema: ``pickpoint/pipeline/schemas/harvest_result-2.json``,
:func:`pickpoint.pipeline.schemas.json_schema`)::

    {"schema": "pickpoint.harvest_result/2", "frame_id", "model", "method",
     "image_size": [w, h], "names": {"0": "pickable", ...}, "pickable_ids": [0],
     "point_names": ["cut", ...], "primary_point": "cut", "ripeness_names": [...],
     "counts": {"unripe": 3}, "clusters": [{"id": 0, "members": [0, 2], "xyz_base": [...]}],
     "dropped_out_of_range": 0, "timings_ms": {"model": 12.5},
     "attribute_units": {"diameter_m": {"unit": "m", "description": "..."}},
     "conventions": {...},
     "targets": [{"class_id", "class_name", "pickable", "confidence", "xyxy", "order",
                  "distance_m",
                  "points": {"cut": {"xy": [u, v] | null, "confidence", "depth_m",
                                     "xyz_camera": [x, y, z] | null, "xyz_base": ...}},
                  "attributes": {"diameter_m": 0.021, ...}}]}

Every non-finite number is written ``null`` (a vector whose components are all missing is
``null`` as a whole), and documents are dumped with ``allow_nan=False``: strict JSON. Reading is
strict too: unknown fields are refused (the place for user data is an ``x_`` attribute), and
every value is checked for type and range, the message naming the field and target index.
``pickpoint.harvest_result/1`` documents (one picking point per target) are migrated.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import FileFormatError, ShapeError
from pickpoint.pipeline import _result_checks as chk
from pickpoint.pipeline._result_checks import ATTRIBUTE_KINDS, ATTRIBUTE_UNITS, INT_MAX
from pickpoint.pipeline._result_read import (
    bad,
    check_order,
    check_pickable,
    from_v1,
    read_float,
    read_frame_common,
    read_int,
    read_list,
    read_names,
    read_strings,
    read_vector,
    refuse_constant,
    require,
    show,
)
from pickpoint.pipeline.result import SCHEMA, SCHEMA_V1

__all__ = ["CONVENTIONS", "to_dict", "from_dict", "to_json", "from_json"]

#: Written into every document, so that a reader without pickpoint knows the units and frames.
CONVENTIONS = {
    "xy": "pixels, origin at the image's top-left corner",
    "xyz": "metres; camera optical frame x right, y down, z forward",
    "xyz_base": "metres; robot base frame, T_base_camera @ xyz_camera",
    "order": "harvest order 0..k-1 among the ordered targets, -1 for the others",
    "primary_point": "the point that distance_m and order refer to",
    "missing": "null: a missing or non-finite value",
}
_EXTENSION_UNIT = {"unit": "", "description": "user extension (no declared unit)"}
_FRAME_KEYS = (
    "schema", "frame_id", "model", "method", "image_size", "names", "pickable_ids", "point_names",
    "primary_point", "ripeness_names", "counts", "clusters", "dropped_out_of_range",
    "timings_ms", "attribute_units", "conventions", "targets",
)  # fmt: skip
_TARGET_KEYS = ("class_id", "class_name", "pickable", "confidence", "xyxy", "order",
                "distance_m", "points", "attributes")  # fmt: skip
_TARGET_REQUIRED = ("class_id", "confidence", "xyxy", "order", "distance_m", "points")
_POINT_KEYS = ("xy", "confidence", "depth_m", "xyz_camera", "xyz_base")


# ---- writing ----------------------------------------------------------------------------------
def _num(v: Any) -> float | None:
    f = float(v)
    return f if np.isfinite(f) else None


def _finite_list(a: np.ndarray) -> list[float | None]:
    return [_num(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def _vector(a: np.ndarray) -> list[float | None] | None:
    """A point's coordinates; ``null`` when no component is finite."""
    values = _finite_list(a)
    return None if all(v is None for v in values) else values


def _attr(v: Any) -> Any:
    if v is None or isinstance(v, dict):  # mask_rle
        return None if v is None else {"size": list(v["size"]), "counts": v["counts"]}
    if isinstance(v, np.ndarray):  # a row of an (N, k) extension
        return [_attr(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    return _num(v)


def _cluster(c: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"id": int(c["id"]), "members": [int(m) for m in c["members"]]}
    for key in ("xyz_base", "xyz_camera"):
        if key in c:
            out[key] = _vector(np.asarray(c[key], dtype=np.float64))
    return out


def to_dict(r: Any) -> dict[str, Any]:
    """The ``pickpoint.harvest_result/2`` document of a result (see the module docstring)."""
    names = r.class_names()
    pickable = r.pickable
    targets = []
    for i in range(len(r)):
        points = {
            name: {
                "xy": _vector(r.points_xy[i, k]),
                "confidence": _num(r.points_conf[i, k]),
                "depth_m": _num(r.points_depth_m[i, k]),
                "xyz_camera": _vector(r.points_xyz_camera[i, k]),
                "xyz_base": _vector(r.points_xyz_base[i, k]),
            }
            for k, name in enumerate(r.point_names)
        }
        targets.append(
            {
                "class_id": int(r.class_id[i]),
                "class_name": names[i],
                "pickable": bool(pickable[i]),
                "confidence": _num(r.confidence[i]),
                "xyxy": _finite_list(r.xyxy[i]),
                "order": int(r.order[i]),
                "distance_m": _num(r.distance_m[i]),
                "points": points,
                "attributes": {a: _attr(col[i]) for a, col in r.attributes.items()},
            }
        )
    units = {
        a: {"unit": ATTRIBUTE_UNITS[a][0], "description": ATTRIBUTE_UNITS[a][1]}
        if a in ATTRIBUTE_UNITS
        else dict(_EXTENSION_UNIT)
        for a in r.attributes
    }
    return {
        "schema": SCHEMA,
        "frame_id": r.frame_id,
        "model": r.model,
        "method": r.method,
        "image_size": list(r.image_size),
        "names": {str(k): v for k, v in r.names.items()},
        "pickable_ids": list(r.pickable_ids),
        "point_names": list(r.point_names),
        "primary_point": r.primary_point,
        "ripeness_names": list(r.ripeness_names),
        "counts": dict(r.counts),
        "clusters": [_cluster(c) for c in r.clusters],
        "dropped_out_of_range": int(r.dropped_out_of_range),
        "timings_ms": {k: _num(v) for k, v in r.timings_ms.items()},
        "attribute_units": units,
        "conventions": dict(CONVENTIONS),
        "targets": targets,
    }


def to_json(r: Any, path: str | Path | None = None, indent: int | None = 2) -> str:
    """:func:`to_dict` as strict JSON text (``allow_nan=False``), written to ``path`` if given."""
    text = json.dumps(to_dict(r), indent=indent, allow_nan=False)
    if path is not None:
        Path(path).write_text(text)
    return text


# ---- reading: documents -----------------------------------------------------------------------
def from_dict(cls: Any, data: Any) -> Any:
    """A ``cls`` (:class:`HarvestResult`) from a ``/2`` document, or a ``/1`` one migrated.

    Required (``/2``): ``schema``, ``names``, ``pickable_ids``, ``image_size``, ``point_names``,
    ``primary_point``, ``targets``, and per target ``class_id``, ``confidence``, ``xyxy``,
    ``order``, ``distance_m`` and ``points`` with exactly the ``point_names``, each with
    ``xy``, ``confidence``, ``depth_m``, ``xyz_camera``, ``xyz_base``. Optional: ``frame_id``,
    ``model``, ``method`` (default ``starbl``), ``ripeness_names``, ``counts``, ``clusters``,
    ``dropped_out_of_range``, ``timings_ms``, ``attribute_units`` (it declares the attributes
    every target must have; without it the first target's attribute names do), ``conventions``;
    per target ``class_name`` and ``pickable`` (derived; checked when present) and
    ``attributes``. ``null`` stands for NaN in float fields.

    Raises:
        FileFormatError: another schema, a missing, unknown or wrong-typed field, a value out
            of range, class ids not in ``names``, an ``order`` that is not 0..k-1, clusters
            that name missing targets..., naming the field and target index.
    """
    if not isinstance(data, dict) or data.get("schema") not in (SCHEMA, SCHEMA_V1):
        got = data.get("schema") if isinstance(data, dict) else type(data).__name__
        raise FileFormatError(
            f"not a {SCHEMA} document (schema: {show(got)}; pickpoint reads {SCHEMA} and "
            f"{SCHEMA_V1})"
        )
    try:
        return from_v1(cls, data) if data["schema"] == SCHEMA_V1 else _from_v2(cls, data)
    except ShapeError as exc:  # a check shared with the constructor, or the constructor itself
        raise FileFormatError(f"harvest result: {exc}") from None


def _attribute_set(data: dict[str, Any]) -> list[str] | None:
    if "attribute_units" not in data:
        return None
    units = data["attribute_units"]
    if not isinstance(units, dict):
        raise bad("attribute_units", "a mapping of attribute name to {unit, description}", units)
    for name, entry in units.items():
        _attribute_name(name, f"attribute_units[{name!r}]")
        if (
            not isinstance(entry, dict)
            or set(entry) != {"unit", "description"}
            or not all(isinstance(x, str) for x in entry.values())
        ):
            raise bad(f"attribute_units[{name!r}]", "{'unit': text, 'description': text}", entry)
        if name in ATTRIBUTE_UNITS and entry["unit"] != ATTRIBUTE_UNITS[name][0]:
            raise bad(f"attribute_units[{name!r}].unit", repr(ATTRIBUTE_UNITS[name][0]),
                       entry["unit"])  # fmt: skip
    return list(units)


def _attribute_name(name: Any, where: str) -> None:
    if name in ATTRIBUTE_UNITS or (isinstance(name, str) and chk.EXTENSION_RE.fullmatch(name)):
        return
    raise FileFormatError(
        f"harvest result: {where}: unknown attribute {show(name)}; the known ones are "
        f"{sorted(ATTRIBUTE_UNITS)}, a user extension's name starts with 'x_'"
    )


def _read_attribute(name: str, v: Any, where: str, ripeness_top: int) -> Any:
    if name == "mask_rle":
        return v  # checked (and normalised) by chk.rle once the image size is known
    if name in ATTRIBUTE_KINDS:
        dtype, lo, hi = ATTRIBUTE_KINDS[name]
        if dtype is np.int64:
            return read_int(v, where, int(lo), ripeness_top if name == "ripeness" else INT_MAX)
        return read_float(v, where, True, lo, hi)
    if isinstance(v, list):  # an (N, k) extension
        if not v:
            raise bad(where, "a number, null or a non-empty list of them", v)
        return [_read_extension_value(x, f"{where}[{k}]") for k, x in enumerate(v)]
    return _read_extension_value(v, where)


def _read_extension_value(v: Any, where: str) -> int | float:
    if isinstance(v, int) and not isinstance(v, bool):
        if not -(2**63) <= v < 2**63:
            raise bad(where, "an integer within int64", v)
        return v
    return read_float(v, where, False)


def _extension_column(name: str, values: list[Any]) -> np.ndarray:
    """int64 when every value is an integer, else float64 (``null`` -> NaN); the same shape
    (scalar or list of k) for every target."""
    widths = {len(v) if isinstance(v, list) else None for v in values}
    if len(widths) > 1:
        raise FileFormatError(
            f"harvest result: targets[*].attributes[{name!r}] must have the same shape for "
            "every target (a number, or lists of one length), got lengths "
            f"{sorted(map(str, widths))}"
        )
    flat = [x for v in values for x in (v if isinstance(v, list) else [v])]
    is_int = all(isinstance(x, int) for x in flat)
    return np.asarray(values, dtype=np.int64 if is_int else np.float64)


def _from_v2(cls: Any, data: dict[str, Any]) -> Any:
    unknown = [k for k in data if k not in _FRAME_KEYS]
    if unknown:
        raise FileFormatError(
            f"harvest result: unknown field(s) {show(sorted(map(str, unknown)))} (user data "
            "belongs in targets[*].attributes under an 'x_' name)"
        )
    names = read_names(require(data, "names"))
    point_names = require(data, "point_names")
    if not isinstance(point_names, list) or not point_names:
        raise bad("point_names", "a non-empty list of point names", point_names)
    for k, p in enumerate(point_names):
        if not isinstance(p, str) or not chk.NAME_RE.fullmatch(p):
            raise bad(f"point_names[{k}]", "a name of letters, digits and '_' starting with a "
                       "letter (at most 64)", p)  # fmt: skip
        if p in point_names[:k]:
            raise FileFormatError(f"harvest result: point_names has {p!r} twice")
    primary = require(data, "primary_point")
    if primary not in point_names:
        raise bad("primary_point", f"one of point_names {point_names}", primary)
    ripeness_names = read_strings(data.get("ripeness_names", []), "ripeness_names")
    method = data.get("method", "starbl")
    if not isinstance(method, str):
        raise bad("method", "a string", method)
    frame = read_frame_common(data)
    declared = _attribute_set(data)
    conventions = data.get("conventions", {})
    if not isinstance(conventions, dict) or not all(
        isinstance(v, str) for v in conventions.values()
    ):
        raise bad("conventions", "a mapping of name to text", conventions)
    targets = require(data, "targets")
    if not isinstance(targets, list):
        raise bad("targets", "a list of targets", targets)
    n, p = len(targets), len(point_names)
    cols: dict[str, list] = {k: [] for k in chk.ARRAY_FIELDS}
    attrs: dict[str, list] = {}
    ripeness_top = len(ripeness_names) - 1 if ripeness_names else INT_MAX
    for i, t in enumerate(targets):
        where = f"targets[{i}]"
        if not isinstance(t, dict):
            raise bad(where, "a mapping of target fields", t)
        extra = [k for k in t if k not in _TARGET_KEYS]
        if extra:
            raise FileFormatError(f"harvest result: {where} has unknown field(s) "
                                  f"{show(sorted(map(str, extra)))}")  # fmt: skip
        for key in _TARGET_REQUIRED:
            require(t, key, where)
        cid = read_int(t["class_id"], f"{where}.class_id", 0)
        if names and cid not in names:
            raise FileFormatError(f"harvest result: {where}.class_id {cid} is not a key of names "
                                  f"({sorted(names)})")  # fmt: skip
        want = names.get(cid, str(cid))
        if "class_name" in t and t["class_name"] != want:
            raise bad(f"{where}.class_name", f"{want!r} (names[{cid}])", t["class_name"])
        box = read_list(t["xyxy"], f"{where}.xyxy", 4, True)
        if box[2] < box[0] or box[3] < box[1]:
            raise bad(f"{where}.xyxy", "[x0, y0, x1, y1] with x0 <= x1 and y0 <= y1", box)
        cols["class_id"].append(cid)
        cols["confidence"].append(read_float(t["confidence"], f"{where}.confidence", True, 0, 1))
        cols["xyxy"].append(box)
        cols["order"].append(read_int(t["order"], f"{where}.order", -1))
        cols["distance_m"].append(read_float(t["distance_m"], f"{where}.distance_m", True, 0))
        _read_points(t["points"], f"{where}.points", point_names, cols)
        a = t.get("attributes", {})
        if not isinstance(a, dict):
            raise bad(f"{where}.attributes", "a mapping of attribute name to value", a)
        if declared is None:
            declared = list(a)
        source = "attribute_units" if "attribute_units" in data else "targets[0].attributes"
        for name in a:
            _attribute_name(name, f"{where}.attributes")
            if name not in declared:
                raise FileFormatError(f"harvest result: {where}.attributes[{name!r}] is not "
                                      f"declared in {source} ({declared})")  # fmt: skip
        for name in declared:
            at = f"{where}.attributes[{name!r}]"
            if name not in a:
                raise FileFormatError(f"harvest result: {where}.attributes has no {name!r} "
                                      f"(declared in {source})")  # fmt: skip
            attrs.setdefault(name, []).append(_read_attribute(name, a[name], at, ripeness_top))
    check_order(cols["order"])
    arrays = {
        name: np.asarray(cols[name], dtype=dtype).reshape(
            (n, *((p, *tail[1:]) if tail[:1] == (-1,) else tail))
        )
        for name, (tail, dtype) in chk.ARRAY_FIELDS.items()
    }
    attributes: dict[str, Any] = {}
    for name in declared or ():
        values = attrs.get(name, [])
        if name == "mask_rle":  # checked here to name the target in the document's terms
            size = frame["image_size"]
            attributes[name] = [
                chk.rle(m, f"targets[{i}].attributes['mask_rle']", size)
                for i, m in enumerate(values)
            ]
        elif name in ATTRIBUTE_KINDS:
            attributes[name] = np.asarray(values, dtype=ATTRIBUTE_KINDS[name][0]).reshape(n)
        else:
            attributes[name] = _extension_column(name, values) if n else np.zeros(0)
    counts = chk.counts(data.get("counts", {}), "counts")
    clusters = chk.clusters(
        data.get("clusters", []), n, attributes.get("cluster_id"), "clusters",
        "targets[{i}].attributes['cluster_id']",
    )  # fmt: skip
    result = cls(
        **arrays, point_names=tuple(point_names), primary_point=primary, attributes=attributes,
        names=names, method=method, counts=counts, clusters=clusters,
        ripeness_names=tuple(ripeness_names), **frame,
    )  # fmt: skip
    check_pickable(result, targets)
    return result


def _read_points(points: Any, where: str, point_names: list[str], cols: dict[str, list]) -> None:
    if not isinstance(points, dict):
        raise bad(where, "a mapping of point name to point", points)
    for name in points:
        if name not in point_names:
            raise FileFormatError(f"harvest result: {where}[{show(name)}] is not one of "
                                  f"point_names {point_names}")  # fmt: skip
    row: dict[str, list] = {"points_xy": [], "points_conf": [], "points_depth_m": [],
                            "points_xyz_camera": [], "points_xyz_base": []}  # fmt: skip
    for name in point_names:
        at = f"{where}[{name!r}]"
        if name not in points:
            raise FileFormatError(f"harvest result: {where} has no point {name!r} "
                                  f"(point_names {point_names})")  # fmt: skip
        pt = points[name]
        if not isinstance(pt, dict):
            raise bad(at, "a mapping with " + ", ".join(_POINT_KEYS), pt)
        extra = [k for k in pt if k not in _POINT_KEYS]
        if extra:
            raise FileFormatError(f"harvest result: {at} has unknown field(s) "
                                  f"{show(sorted(map(str, extra)))}")  # fmt: skip
        for key in _POINT_KEYS:
            require(pt, key, at)
        row["points_xy"].append(read_vector(pt["xy"], f"{at}.xy", 2, True))
        row["points_conf"].append(read_float(pt["confidence"], f"{at}.confidence", True, 0, 1))
        row["points_depth_m"].append(read_float(pt["depth_m"], f"{at}.depth_m", True, 0))
        row["points_xyz_camera"].append(read_vector(pt["xyz_camera"], f"{at}.xyz_camera", 3, False))
        row["points_xyz_base"].append(read_vector(pt["xyz_base"], f"{at}.xyz_base", 3, False))
    for key, values in row.items():
        cols[key].append(values)


def from_json(cls: Any, text_or_path: str | Path) -> Any:
    """Read a result from JSON text (a ``str`` starting with ``{`` or ``[``) or a file path;
    ``NaN`` / ``Infinity`` tokens and every defect :func:`from_dict` refuses raise
    :class:`FileFormatError` naming the file."""
    is_text = isinstance(text_or_path, str) and text_or_path.lstrip()[:1] in ("{", "[")
    p = None if is_text else Path(text_or_path)
    where = str(p) if p is not None else "JSON text"
    try:
        text = p.read_text(encoding="utf-8") if p is not None else str(text_or_path)
        data = json.loads(text, parse_constant=refuse_constant)
    except (OSError, ValueError, RecursionError) as exc:
        raise FileFormatError(f"{where}: cannot read harvest result ({exc})") from None
    try:
        return from_dict(cls, data)
    except FileFormatError as exc:
        raise FileFormatError(f"{where}: {exc}") from None
