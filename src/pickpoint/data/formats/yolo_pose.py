"""Ultralytics YOLO-pose labels and ``data.yaml``.

One text file per image, one line per object: ``class cx cy w h`` (normalised to [0, 1]) followed
by ``K`` keypoints of ``D`` values (``px py`` or ``px py v``), as Ultralytics' pose task expects
with ``kpt_shape: [K, D]``. Unlabelled keypoints are written ``0 0 0`` (COCO convention).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.formats.common import (
    ClipCounts,
    ImageAnn,
    ObjectAnn,
    image_size,
    validate_object,
)
from pickpoint.errors import ConfigError, FileFormatError

DECIMALS = 6


def _f(v: float) -> str:
    s = f"{v:.{DECIMALS}f}"
    return "0" if s in ("0.000000", "-0.000000") else s


#: Tolerance of normalised label values (1e-6 of the image size: the precision written).
EPS = 1e-6


class _Detection:
    """The ``kpt_shape`` of a detection dataset: class and box only, no keypoint columns."""

    def __repr__(self) -> str:
        return "DETECTION"


#: ``kpt_shape`` of a detection dataset (no keypoints): pass it to :func:`read_labels`.
DETECTION = _Detection()


def kpt_shape_of(kpt_shape: Any, where: str = "kpt_shape") -> tuple[int, int]:
    """Validate ``[K, D]``: ``K >= 1`` keypoints of ``D`` in (2, 3) values -> ``(K, D)``."""
    try:
        k, d = kpt_shape
        ok = all(isinstance(v, int | np.integer) and not isinstance(v, bool) for v in (k, d))
    except (TypeError, ValueError):
        ok = False
    if not ok or int(k) < 1 or int(d) not in (2, 3):
        raise ConfigError(f"{where}: expected [K, D] with K >= 1 and D 2 or 3, got {kpt_shape!r}")
    return int(k), int(d)


def _kpt_dim(kpt_dim: Any) -> int:
    if kpt_dim not in (2, 3) or isinstance(kpt_dim, bool):
        raise ConfigError(f"kpt_dim: expected 2 or 3 values per keypoint, got {kpt_dim!r}")
    return int(kpt_dim)


def format_line(
    obj: ObjectAnn, width: int, height: int, kpt_dim: int = 3, where: str = "<labels>"
) -> str:
    """One label line for ``obj`` in an image of ``width`` x ``height`` pixels.

    ``obj`` is validated first (finite, inside the image, positive size; see
    :mod:`pickpoint.data.formats.common`): a bad object raises :class:`FileFormatError` naming
    ``where`` instead of writing ``nan`` or a value outside [0, 1].
    """
    kpt_dim = _kpt_dim(kpt_dim)
    width, height = image_size(width, where, "width"), image_size(height, where, "height")
    checked = validate_object(obj, width, height, where, hint=False)
    assert checked is not None  # only clip drops objects
    x0, y0, x1, y1 = checked.box
    vals = [
        _f((x0 + x1) / 2 / width),
        _f((y0 + y1) / 2 / height),
        _f((x1 - x0) / width),
        _f((y1 - y0) / height),
    ]
    for x, y, v in checked.keypoints:
        vals += [_f(x / width), _f(y / height)]
        if kpt_dim == 3:
            vals.append(str(int(v)))
    return " ".join([str(int(checked.cls)), *vals])


def format_labels(ann: ImageAnn, kpt_dim: int = 3, where: str | None = None) -> str:
    """The whole label file of one image (empty string for an image without objects).

    Every object must have the same number of keypoints; errors name ``where: objects[i]``.
    """
    where = where or ann.file_name or "<labels>"
    image_size(ann.width, where, "width"), image_size(ann.height, where, "height")
    ks = {o.keypoints.shape[0] for o in ann.objects}
    if len(ks) > 1:
        raise FileFormatError(f"{where}: objects have different keypoint counts {sorted(ks)}")
    return "".join(
        format_line(o, ann.width, ann.height, kpt_dim, f"{where}: objects[{i}]") + "\n"
        for i, o in enumerate(ann.objects)
    )


def write_labels(path: str | Path, ann: ImageAnn, kpt_dim: int = 3) -> Path:
    """Validate and write the label file of ``ann`` (nothing is written when it is invalid)."""
    path = Path(path)
    text = format_labels(ann, kpt_dim, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def parse_line(
    line: str,
    width: int,
    height: int,
    kpt_shape: Sequence[int],
    where: str = "<string>",
    clip: bool = False,
    counts: ClipCounts | None = None,
    n_classes: int | None = None,
) -> ObjectAnn | None:
    """Parse one label line; ``where`` (e.g. ``"labels/a.txt:3"``) goes into error messages.

    Values are normalised to the image; the de-normalised object is validated like every
    reader's (:func:`~pickpoint.data.formats.common.validate_object`, round-off tolerance
    :data:`EPS` of the image size). Returns ``None`` only when ``clip`` dropped the object.
    ``kpt_shape=DETECTION`` reads a detection label (5 columns, no keypoints).
    """
    k, d = (0, 3) if kpt_shape is DETECTION else kpt_shape_of(kpt_shape)
    width, height = image_size(width, where, "width"), image_size(height, where, "height")
    if not isinstance(line, str):
        raise FileFormatError(f"{where}: expected a text line, got {type(line).__name__}")
    parts = line.split()
    expected = 5 + k * d
    if len(parts) != expected:
        raise FileFormatError(
            f"{where}: expected {expected} columns (class, 4 box values, {k} keypoints x {d}),"
            f" got {len(parts)}"
        )
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise FileFormatError(f"{where}: non-numeric value in {line.strip()!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise FileFormatError(f"{where}: NaN or infinite value in {line.strip()!r}")
    if vals[0] != int(vals[0]) or vals[0] < 0:
        raise FileFormatError(f"{where}: class id {parts[0]!r} is not a non-negative integer")
    cls = int(vals[0])
    if n_classes is not None and cls >= n_classes:
        raise FileFormatError(f"{where}: class id {cls} outside names (0..{n_classes - 1})")
    cx, cy, bw, bh = vals[1:5]
    box = (
        (cx - bw / 2) * width,
        (cy - bh / 2) * height,
        (cx + bw / 2) * width,
        (cy + bh / 2) * height,
    )
    kp = np.array(vals[5:], dtype=np.float64).reshape(k, d)
    if d == 2:
        kp = np.concatenate([kp, np.where((kp == 0).all(axis=1), 0.0, 2.0)[:, None]], axis=1)
    kp[:, 0] *= width
    kp[:, 1] *= height
    return validate_object(ObjectAnn(cls, box, kp), width, height, where, clip, counts)


def read_labels(
    path: str | Path,
    width: int,
    height: int,
    kpt_shape: Sequence[int] | _Detection,
    file_name: str = "",
    clip: bool = False,
    n_classes: int | None = None,
) -> ImageAnn:
    """Read a label file into an :class:`ImageAnn` (image size needed to de-normalise).

    Every line is validated (:func:`parse_line`); with ``clip`` out-of-image geometry is clipped
    and counted in ``ImageAnn.clipped`` instead of refused. ``kpt_shape`` :data:`DETECTION`
    reads detection labels (class and box only).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read label file ({exc})") from None
    counts = ClipCounts()
    objs = [
        parse_line(line, width, height, kpt_shape, f"{path}:{i}", clip, counts, n_classes)
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip()
    ]
    return ImageAnn(file_name or path.stem, int(width), int(height), [o for o in objs if o], counts)


def write_data_yaml(
    path: str | Path,
    names: Sequence[str],
    kpt_shape: Sequence[int] | None = (1, 3),
    flip_idx: Sequence[int] | None = None,
    channels: int = 4,
    splits: Sequence[str] = ("train", "val", "test"),
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``data.yaml`` with relative paths only.

    There is deliberately no ``path`` key: Ultralytics then resolves ``train``/``val``/``test``
    against the yaml's own folder, so the dataset can be moved. (``path: .`` would mean the
    *current working directory* to Ultralytics, and a relative ``path`` that does not exist is
    taken relative to its global ``datasets_dir``.)

    ``kpt_shape=None`` writes a detection dataset (no ``kpt_shape`` / ``flip_idx`` keys).
    """
    import yaml

    data: dict[str, Any] = {s: f"images/{s}" for s in splits}
    if kpt_shape is None:
        data.update({"channels": int(channels), "names": dict(enumerate(names))})
        data.update(extra or {})
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        return path
    k = int(kpt_shape[0])
    flip = list(range(k)) if flip_idx is None else [int(i) for i in flip_idx]
    if sorted(flip) != list(range(k)):
        raise ConfigError(f"flip_idx {flip} is not a permutation of the {k} keypoints")
    data.update(
        {
            "channels": int(channels),
            "kpt_shape": [k, int(kpt_shape[1])],
            "flip_idx": flip,
            "names": {i: n for i, n in enumerate(names)},
        }
    )
    if extra:
        data.update(extra)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def read_data_yaml(path: str | Path) -> dict[str, Any]:
    """Read and validate ``data.yaml``: ``names`` becomes a list of strings, ``kpt_shape`` a
    tuple ``(K, D)``, ``kpt_names`` (optional, Ultralytics' ``{class: [names]}`` or a plain
    list) one list of ``K`` strings. Errors name the file and field."""
    from pickpoint.files import read_yaml

    path = Path(path)
    data = read_yaml(path, "data.yaml")
    if not isinstance(data, dict):
        raise FileFormatError(f"{path}: expected a mapping at the top level")
    names = data.get("names")
    if isinstance(names, dict):
        try:
            keys = sorted(int(k) for k in names)
        except (TypeError, ValueError):
            raise FileFormatError(f"{path}: field 'names' must map 0..n-1 to names") from None
        if keys != list(range(len(keys))) or len(keys) != len(names):
            raise FileFormatError(f"{path}: field 'names' must map 0..n-1 to names, got {keys}")
        names = [names[k] if k in names else names[str(k)] for k in keys]
    if not isinstance(names, list) or not names:
        raise FileFormatError(f"{path}: field 'names' missing or empty")
    if not all(isinstance(n, str | int) and not isinstance(n, bool) for n in names):
        raise FileFormatError(f"{path}: field 'names' must hold strings, got {names!r}")
    data["names"] = [str(n) for n in names]
    kpt = data.get("kpt_shape")
    if kpt is not None:
        try:
            data["kpt_shape"] = kpt_shape_of(kpt, f"{path}: field 'kpt_shape'")
        except ConfigError as exc:
            raise FileFormatError(str(exc)) from None
    kn = data.get("kpt_names")
    if kn is not None:
        if isinstance(kn, dict) and kn:
            kn = next(iter(kn.values()))  # Ultralytics: one list per class; pickpoint: all equal
        k = data["kpt_shape"][0] if kpt is not None else None
        if not (isinstance(kn, list) and all(isinstance(n, str) for n in kn)) or (
            k is not None and len(kn) != k
        ):
            raise FileFormatError(
                f"{path}: field 'kpt_names' must list the {k or 'K'} keypoint names, got {kn!r}"
            )
        data["kpt_names"] = kn
    return data
