"""Field checks shared by :class:`~pickpoint.pipeline.result.HarvestResult` and its JSON reader.

Every checker takes ``where`` (the field's path as the caller names it: ``HarvestResult.counts``
in the constructor, ``counts`` in a document) and raises :class:`ShapeError` with a message that
starts with it; the JSON reader turns that into a ``FileFormatError``.
"""

from __future__ import annotations

import operator
import re
from typing import Any

import numpy as np

from pickpoint.errors import ShapeError

#: Per-target attributes: name -> (unit, description). Units follow the package conventions
#: (metres); "" is dimensionless. Any other attribute name must start with
#: :data:`EXTENSION_PREFIX` (a user extension, no declared unit).
ATTRIBUTE_UNITS: dict[str, tuple[str, str]] = {
    "ripeness": ("", "ripeness stage index, 0 = least ripe (the frame's ripeness_names name the "
                     "stages; seed 001 classes, seed 002), -1 unknown"),
    "diameter_m": ("m", "fruit diameter (seed 002), NaN unknown"),
    "gripper_opening_m": ("m", "gripper opening needed to grasp the target (seed 001 grasp "
                               "points, seed 002 gripper), NaN unknown"),
    "cluster_id": ("", "id of the frame cluster that lists the target (seed 003), -1 none"),
    "pickable_score": ("", "probability in [0, 1] that the target can be picked, NaN unknown"),
    "mask_rle": ("", "instance mask as COCO RLE {size: [height, width], counts} (column-major; "
                     "counts a compressed string or a list of run lengths), null none"),
}  # fmt: skip

#: Prefix of user-defined attribute names (int64 or float64, (N,) or (N, k), no unit).
EXTENSION_PREFIX = "x_"

#: name -> (dtype, lowest, highest) of the numeric attributes above (None: no bound).
ATTRIBUTE_KINDS: dict[str, tuple[Any, float | None, float | None]] = {
    "ripeness": (np.int64, -1, None),
    "diameter_m": (np.float32, 0.0, None),
    "gripper_opening_m": (np.float32, 0.0, None),
    "cluster_id": (np.int64, -1, None),
    "pickable_score": (np.float32, 0.0, 1.0),
}

#: Per-target arrays: name -> (shape after N, dtype); -1 stands for P (the number of points).
ARRAY_FIELDS: dict[str, tuple[tuple[int, ...], Any]] = {
    "class_id": ((), np.int64),
    "confidence": ((), np.float32),
    "xyxy": ((4,), np.float32),
    "points_xy": ((-1, 2), np.float32),
    "points_conf": ((-1,), np.float32),
    "points_depth_m": ((-1,), np.float32),
    "points_xyz_camera": ((-1, 3), np.float64),
    "points_xyz_base": ((-1, 3), np.float64),
    "distance_m": ((), np.float32),
    "order": ((), np.int64),
}

INT_MAX = 2**31 - 1  # class ids, harvest ranks, sizes: anything larger is not a real value
F32_MAX = float(np.finfo(np.float32).max)
NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
EXTENSION_RE = re.compile(r"x_[A-Za-z0-9_]{1,62}")
RLE_COUNTS_RE = re.compile(r"[0-o]*")  # COCO compressed RLE: characters 48..111


def attribute_unit_text(name: str) -> str:
    """The description the JSON Schema gives an attribute: its description and unit."""
    unit, text = ATTRIBUTE_UNITS[name]
    return f"{text}. Unit: {unit}." if unit else f"{text}. Dimensionless."


def show(value: Any, limit: int = 60) -> str:
    text = repr(value)
    text = text if len(text) <= limit else text[: limit - 3] + "..."
    return f"{text} ({type(value).__name__})"


def integer(where: str, v: Any, lo: int = -1, hi: int = INT_MAX) -> int:
    """An integer (Python or NumPy, not bool) in [lo, hi]."""
    if not isinstance(v, bool | np.bool_):
        try:
            i = operator.index(v)
        except TypeError:
            i = None
        if i is not None and lo <= i <= hi:
            return int(i)
    raise ShapeError(f"{where} must be an integer in [{lo}, {hi}], got {show(v)}")


def add_point_axis(value: Any, width: int) -> Any:
    """(N,) / (N, width) -> (N, 1) / (N, 1, width); anything else unchanged (the constructor
    then names the shape)."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        return value
    if arr.size == 0:
        return arr.reshape((0, 1, width) if width else (0, 1))
    return arr[:, None] if arr.ndim == (2 if width else 1) else arr


def array(name: str, value: Any, dtype: Any, tail: tuple[int, ...]) -> np.ndarray:
    """``value`` as an (N, *tail) array of ``dtype``; integers must be integral and within
    int32, floats within float32 where ``dtype`` is float32 (NaN / inf are "missing")."""
    where = f"HarvestResult.{name}"
    shape = "(" + ", ".join(["N", *map(str, tail)]) + ")"
    try:
        raw = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ShapeError(f"{where} must be a numeric array of shape {shape} ({exc})") from None
    if raw.size and raw.dtype.kind not in "iuf":
        raise ShapeError(f"{where} must hold numbers, got dtype {raw.dtype}")
    if raw.size == 0:
        raw = raw.reshape((0, *tail)) if raw.ndim <= 1 or raw.shape[0] == 0 else raw
    if raw.shape[1:] != tail:
        raise ShapeError(f"{where} must have shape {shape}, got {raw.shape}")
    if np.dtype(dtype).kind == "i":
        lo = 0 if name == "class_id" else -1
        if raw.dtype.kind == "f":
            bad = ~np.isfinite(raw) | (raw != np.round(raw))
            if bad.any():
                raise ShapeError(f"{where}[{_first(bad)}] must be an integer, got {raw[bad][0]}")
        bad = (raw < lo) | (raw > INT_MAX)
        if bad.any():
            raise ShapeError(
                f"{where}[{_first(bad)}] must be in [{lo}, {INT_MAX}], got {raw[bad][0]}"
            )
        return raw.astype(dtype, copy=False)
    if np.dtype(dtype) == np.float32 and raw.dtype.kind == "f" and raw.dtype.itemsize > 4:
        big = np.isfinite(raw) & (np.abs(raw) > F32_MAX)
        if big.any():
            raise ShapeError(f"{where}[{_first(big)}] = {raw[big][0]} is outside float32's range")
    return raw.astype(dtype, copy=False)


def _first(mask: np.ndarray) -> str:
    """Index of the first True of ``mask`` as text, e.g. ``2`` or ``2, 1``."""
    idx = np.argwhere(mask)[0]
    return ", ".join(str(int(i)) for i in idx)


def point_names(names: Any) -> tuple[str, ...]:
    if isinstance(names, str) or not hasattr(names, "__iter__"):
        raise ShapeError(f"HarvestResult.point_names must be a sequence of names, got "
                         f"{show(names)}")  # fmt: skip
    out = tuple(names)
    if not out:
        raise ShapeError("HarvestResult.point_names must name at least one point")
    for k, name in enumerate(out):
        if not isinstance(name, str) or not NAME_RE.fullmatch(name):
            raise ShapeError(
                f"HarvestResult.point_names[{k}] must be a name of letters, digits and '_' "
                f"starting with a letter (at most 64), got {show(name)}"
            )
        if name in out[:k]:
            raise ShapeError(f"HarvestResult.point_names has {name!r} twice: {list(out)}")
    return out


def class_names(names: Any) -> dict[int, str]:
    if not isinstance(names, dict):
        raise ShapeError(f"HarvestResult.names must be a mapping of class id to name, got "
                         f"{show(names)}")  # fmt: skip
    out = {}
    for k, v in names.items():
        cid = integer(f"HarvestResult.names key {k!r}", k, 0)
        if not isinstance(v, str):
            raise ShapeError(f"HarvestResult.names[{cid}] must be a class name, got {show(v)}")
        out[cid] = v
    return out


def text_tuple(name: str, values: Any) -> tuple[str, ...]:
    if isinstance(values, str) or not hasattr(values, "__iter__"):
        raise ShapeError(f"HarvestResult.{name} must be a sequence of names, got {show(values)}")
    out = tuple(values)
    for k, v in enumerate(out):
        if not isinstance(v, str):
            raise ShapeError(f"HarvestResult.{name}[{k}] must be a string, got {show(v)}")
    return out


def counts(values: Any, where: str = "HarvestResult.counts") -> dict[str, int]:
    """Frame counts: name -> integer >= 0."""
    if not isinstance(values, dict):
        raise ShapeError(f"{where} must be a mapping of name to count, got {show(values)}")
    out = {}
    for k, v in values.items():
        if not isinstance(k, str) or not k:
            raise ShapeError(f"{where} key {k!r} must be a non-empty string")
        out[k] = integer(f"{where}[{k!r}]", v, 0)
    return out


def timings(values: Any, where: str = "HarvestResult.timings_ms") -> dict[str, float]:
    if not isinstance(values, dict):
        raise ShapeError(f"{where} must be a mapping of stage to milliseconds, got "
                         f"{show(values)}")  # fmt: skip
    out = {}
    for k, v in values.items():
        if not isinstance(k, str):
            raise ShapeError(f"{where} key {k!r} must be a string")
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.number):
            raise ShapeError(f"{where}[{k!r}] must be a number, got {show(v)}")
        out[k] = float(v)
    return out


def _range_check(where: str, arr: np.ndarray, lo: float | None, hi: float | None,
                 names: tuple[str, ...] | None = None) -> None:  # fmt: skip
    """Finite values of ``arr`` within [lo, hi] (NaN / inf are "missing")."""
    fin = np.isfinite(arr)
    bad = fin & False
    if lo is not None:
        bad |= fin & (arr < lo)
    if hi is not None:
        bad |= fin & (arr > hi)
    if bad.any():
        i = np.argwhere(bad)[0]
        at = f"{i[0]}, {names[i[1]]!r}" if names is not None else f"{i[0]}"
        span = f"[{lo}, {hi}]" if hi is not None else f">= {lo}"
        raise ShapeError(f"{where}[{at}] = {arr[tuple(i)]} must be {span} (or NaN)")


def target_values(r: Any) -> None:
    """Value ranges of the per-target arrays of a constructed result."""
    if r.names:
        unknown = ~np.isin(r.class_id, list(r.names))
        if unknown.any():
            i = int(np.argmax(unknown))
            raise ShapeError(f"HarvestResult.class_id[{i}] = {int(r.class_id[i])} is not a key "
                             f"of names ({sorted(r.names)})")  # fmt: skip
    _range_check("HarvestResult.confidence", r.confidence, 0.0, 1.0)
    _range_check("HarvestResult.distance_m", r.distance_m, 0.0, None)
    _range_check("HarvestResult.points_conf", r.points_conf, 0.0, 1.0, r.point_names)
    _range_check("HarvestResult.points_depth_m", r.points_depth_m, 0.0, None, r.point_names)
    b = r.xyxy
    inverted = (b[:, 2] < b[:, 0]) | (b[:, 3] < b[:, 1])  # NaN compares False: missing is fine
    if inverted.any():
        i = int(np.argmax(inverted))
        raise ShapeError(f"HarvestResult.xyxy[{i}] = {b[i].tolist()} must have x0 <= x1 and "
                         "y0 <= y1")  # fmt: skip
    order_numbers("HarvestResult.order", r.order)


def order_numbers(where: str, order: np.ndarray) -> None:
    ordered = np.sort(order[order >= 0])
    if not np.array_equal(ordered, np.arange(ordered.size)):
        raise ShapeError(
            f"{where} must number the ordered targets 0..k-1 (-1 for the others), got "
            f"{np.asarray(order).tolist()[:20]}"
        )


def rle(v: Any, where: str, image_size: tuple[int, int] = (0, 0)) -> dict[str, Any] | None:
    """A COCO RLE mask ``{"size": [h, w], "counts": str | [int, ...]}`` or ``None``; ``bytes``
    counts (as pycocotools returns them) become text. The size must be the image's when the
    result knows it."""
    if v is None:
        return None
    if not isinstance(v, dict) or set(v) != {"size", "counts"}:
        raise ShapeError(f"{where} must be a COCO RLE {{'size': [h, w], 'counts': ...}} or None, "
                         f"got {show(v)}")  # fmt: skip
    size = v["size"]
    if not isinstance(size, list | tuple | np.ndarray) or len(size) != 2:
        raise ShapeError(f"{where}.size must be [height, width], got {show(size)}")
    h, w = (integer(f"{where}.size[{k}]", s, 0) for k, s in enumerate(size))
    if image_size != (0, 0) and (w, h) != tuple(image_size):
        raise ShapeError(f"{where}.size [{h}, {w}] is not the image's [height, width] "
                         f"[{image_size[1]}, {image_size[0]}]")  # fmt: skip
    c = v["counts"]
    if isinstance(c, bytes):
        try:
            c = c.decode("ascii")
        except UnicodeDecodeError:
            raise ShapeError(f"{where}.counts must be ASCII, got {show(c)}") from None
    if isinstance(c, str):
        if not RLE_COUNTS_RE.fullmatch(c):
            raise ShapeError(f"{where}.counts must be a COCO compressed RLE string (characters "
                             f"'0'..'o'), got {show(c)}")  # fmt: skip
        return {"size": [h, w], "counts": c}
    if isinstance(c, list | tuple | np.ndarray):
        runs = [integer(f"{where}.counts[{k}]", x, 0, h * w) for k, x in enumerate(c)]
        if sum(runs) != h * w:
            raise ShapeError(f"{where}.counts must add up to height x width = {h * w}, "
                             f"got {sum(runs)}")  # fmt: skip
        return {"size": [h, w], "counts": runs}
    raise ShapeError(f"{where}.counts must be a string or a list of run lengths, got {show(c)}")


def attributes(
    values: Any,
    n: int,
    ripeness_names: tuple[str, ...],
    image_size: tuple[int, int],
    where: str = "HarvestResult.attributes",
) -> dict[str, np.ndarray]:
    """Per-target attributes (see :data:`ATTRIBUTE_UNITS`), each with N rows."""
    if not isinstance(values, dict):
        raise ShapeError(f"{where} must be a mapping of name to (N,) array, got {show(values)}")
    out: dict[str, np.ndarray] = {}
    for name, value in values.items():
        at = f"{where}[{name!r}]"
        if name == "mask_rle":
            out[name] = _masks(value, n, at, image_size)
        elif name in ATTRIBUTE_KINDS:
            dtype, lo, hi = ATTRIBUTE_KINDS[name]
            if name == "ripeness" and ripeness_names:
                hi = len(ripeness_names) - 1
            out[name] = _numeric(value, n, at, dtype, lo, hi, extension=False)
        elif isinstance(name, str) and EXTENSION_RE.fullmatch(name):
            out[name] = _numeric(value, n, at, None, None, None, extension=True)
        else:
            raise ShapeError(
                f"{at}: unknown attribute; the known ones are {sorted(ATTRIBUTE_UNITS)}, a user "
                f"extension's name starts with {EXTENSION_PREFIX!r} (then letters, digits, '_')"
            )
    return out


def _masks(value: Any, n: int, at: str, image_size: tuple[int, int]) -> np.ndarray:
    seq = None if isinstance(value, dict | str | bytes) else value
    try:
        seq = list(seq) if seq is not None else None
    except TypeError:
        seq = None
    if seq is None or len(seq) != n:
        raise ShapeError(f"{at} must hold one RLE dict or None per target ({n}), got "
                         f"{show(value)}")  # fmt: skip
    arr = np.empty(n, dtype=object)
    for i, m in enumerate(seq):
        arr[i] = rle(m, f"{at}[{i}]", image_size)
    return arr


def _numeric(value: Any, n: int, at: str, dtype: Any, lo: float | None, hi: float | None,
             extension: bool) -> np.ndarray:  # fmt: skip
    """A numeric attribute: (N,) of ``dtype``; an extension (N,) or (N, k), int64 from
    integers / bools, float64 from floats."""
    try:
        raw = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise ShapeError(f"{at} must be a numeric array with {n} rows ({exc})") from None
    if raw.size == 0 and n == 0 and raw.ndim <= 1:
        raw = raw.reshape(0)
    if raw.size and raw.dtype.kind not in ("biuf" if extension else "iuf"):
        raise ShapeError(f"{at} must hold numbers, got dtype {raw.dtype}")
    ok = (
        raw.ndim >= 1
        and raw.shape[0] == n
        and (raw.ndim == 1 or (extension and raw.ndim == 2 and raw.shape[1] >= 1))
    )
    if not ok:
        shapes = f"({n},) or ({n}, k)" if extension else f"({n},)"
        raise ShapeError(f"{at} must have shape {shapes}, got {raw.shape}")
    if dtype is None:
        dtype = np.float64 if raw.dtype.kind == "f" else np.int64
    if np.dtype(dtype).kind == "i":
        if raw.dtype.kind == "f":
            bad = ~np.isfinite(raw) | (raw != np.round(raw))
            if bad.any():
                raise ShapeError(f"{at}[{_first(bad)}] must be an integer, got {raw[bad][0]}")
        lo_i = -(2**63) if lo is None else lo
        hi_i = 2**63 - 1 if hi is None else hi
        bad = (raw < lo_i) | (raw > hi_i)
        if bad.any():
            raise ShapeError(f"{at}[{_first(bad)}] = {raw[bad][0]} is out of range "
                             f"[{lo_i}, {hi_i}]")  # fmt: skip
        return raw.astype(np.int64)
    if np.dtype(dtype) == np.float32 and raw.dtype.kind == "f":
        big = np.isfinite(raw) & (np.abs(raw.astype(np.float64)) > F32_MAX)
        if big.any():
            raise ShapeError(f"{at}[{_first(big)}] = {raw[big][0]} is outside float32's range")
    arr = raw.astype(dtype)
    _range_check(at, arr, lo, hi)
    return arr


def _vec3(v: Any, where: str) -> list[float]:
    if isinstance(v, str | bytes | dict) or not hasattr(v, "__len__") or len(v) != 3:
        raise ShapeError(f"{where} must be [x, y, z] metres, got {show(v)}")
    out = []
    for k, x in enumerate(v):
        if x is None:
            out.append(float("nan"))
        elif isinstance(x, bool | np.bool_) or not isinstance(x, int | float | np.number):
            raise ShapeError(f"{where}[{k}] must be a number, got {show(x)}")
        else:
            out.append(float(x))
    return out


def clusters(values: Any, n: int, cluster_id: np.ndarray | None,
             where: str = "HarvestResult.clusters",
             cluster_id_where: str = "HarvestResult.attributes['cluster_id'][{i}]",
             ) -> list[dict[str, Any]]:  # fmt: skip
    """Clusters ``{"id", "members", "xyz_base"?, "xyz_camera"?}``: unique ids >= 0, members
    valid target indices, each target in at most one cluster; agreeing with the ``cluster_id``
    attribute when there is one."""
    if isinstance(values, str | bytes | dict) or not hasattr(values, "__iter__"):
        raise ShapeError(f"{where} must be a list of clusters, got {show(values)}")
    out: list[dict[str, Any]] = []
    owner: dict[int, int] = {}
    for c, cl in enumerate(values):
        at = f"{where}[{c}]"
        if not isinstance(cl, dict) or not {"id", "members"} <= set(cl):
            raise ShapeError(f"{at} must be a mapping with 'id' and 'members', got {show(cl)}")
        extra = set(cl) - {"id", "members", "xyz_base", "xyz_camera"}
        if extra:
            raise ShapeError(f"{at} has unknown field(s) {sorted(map(str, extra))} (known: id, "
                             "members, xyz_base, xyz_camera)")  # fmt: skip
        cid = integer(f"{at}.id", cl["id"], 0)
        if any(o["id"] == cid for o in out):
            raise ShapeError(f"{at}.id {cid} is used by an earlier cluster")
        members = cl["members"]
        if isinstance(members, str | bytes | dict) or not hasattr(members, "__iter__"):
            raise ShapeError(f"{at}.members must be a list of target indices, got "
                             f"{show(members)}")  # fmt: skip
        mem = [integer(f"{at}.members[{k}]", m, 0, max(n - 1, 0)) for k, m in enumerate(members)]
        for k, m in enumerate(mem):
            if n == 0:
                raise ShapeError(f"{at}.members[{k}] = {m}: the result has no targets")
            if m in owner:
                raise ShapeError(f"{at}.members[{k}]: target {m} is already in cluster "
                                 f"{owner[m]}")  # fmt: skip
            owner[m] = cid
        entry: dict[str, Any] = {"id": cid, "members": mem}
        for key in ("xyz_base", "xyz_camera"):
            if key in cl:
                entry[key] = _vec3(cl[key], f"{at}.{key}") if cl[key] is not None else [
                    float("nan")] * 3  # fmt: skip
        out.append(entry)
    if cluster_id is not None:
        for i in range(n):
            want = owner.get(i, -1)
            if int(cluster_id[i]) != want:
                raise ShapeError(
                    f"{cluster_id_where.format(i=i)} = "
                    f"{int(cluster_id[i])} disagrees with clusters (target {i} is "
                    + (f"in cluster {want})" if want >= 0 else "in no cluster: -1)")
                )
    return out
