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

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import ConfigError, FileFormatError

DECIMALS = 6


def _f(v: float) -> str:
    s = f"{v:.{DECIMALS}f}"
    return "0" if s in ("0.000000", "-0.000000") else s


def format_line(obj: ObjectAnn, width: int, height: int, kpt_dim: int = 3) -> str:
    """One label line for ``obj`` in an image of ``width`` x ``height`` pixels."""
    x0, y0, x1, y1 = obj.box
    vals = [
        _f((x0 + x1) / 2 / width),
        _f((y0 + y1) / 2 / height),
        _f((x1 - x0) / width),
        _f((y1 - y0) / height),
    ]
    for x, y, v in obj.keypoints:
        if v <= 0:
            x = y = 0.0
        vals += [_f(x / width), _f(y / height)]
        if kpt_dim == 3:
            vals.append(str(int(v)))
    return " ".join([str(int(obj.cls)), *vals])


def format_labels(ann: ImageAnn, kpt_dim: int = 3) -> str:
    """The whole label file of one image (empty string for an image without objects)."""
    return "".join(format_line(o, ann.width, ann.height, kpt_dim) + "\n" for o in ann.objects)


def write_labels(path: str | Path, ann: ImageAnn, kpt_dim: int = 3) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(format_labels(ann, kpt_dim), encoding="utf-8")
    return path


def parse_line(
    line: str, width: int, height: int, kpt_shape: Sequence[int], where: str = "<string>"
) -> ObjectAnn:
    """Parse one label line; ``where`` (e.g. ``"labels/a.txt:3"``) goes into error messages."""
    k, d = int(kpt_shape[0]), int(kpt_shape[1])
    parts = line.split()
    expected = 5 + k * d
    if len(parts) != expected:
        raise FileFormatError(
            f"{where}: expected {expected} columns (class, 4 box values, {k} keypoints x {d}),"
            f" got {len(parts)}"
        )
    try:
        cls = int(parts[0])
        vals = [float(p) for p in parts[1:]]
    except ValueError:
        raise FileFormatError(f"{where}: non-numeric value in {line.strip()!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise FileFormatError(f"{where}: NaN or infinite value in {line.strip()!r}")
    cx, cy, bw, bh = vals[:4]
    box = (
        (cx - bw / 2) * width,
        (cy - bh / 2) * height,
        (cx + bw / 2) * width,
        (cy + bh / 2) * height,
    )
    kp = np.array(vals[4:], dtype=np.float64).reshape(k, d) if k else np.zeros((0, d))
    if d == 2:
        kp = np.concatenate([kp, np.where((kp == 0).all(axis=1), 0.0, 2.0)[:, None]], axis=1)
    kp[:, 0] *= width
    kp[:, 1] *= height
    return ObjectAnn(cls, box, kp)


def read_labels(
    path: str | Path, width: int, height: int, kpt_shape: Sequence[int], file_name: str = ""
) -> ImageAnn:
    """Read a label file into an :class:`ImageAnn` (image size needed to de-normalise)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read label file ({exc})") from None
    objs = [
        parse_line(line, width, height, kpt_shape, f"{path}:{i}")
        for i, line in enumerate(text.splitlines(), start=1)
        if line.strip()
    ]
    return ImageAnn(file_name or path.stem, width, height, objs)


def write_data_yaml(
    path: str | Path,
    names: Sequence[str],
    kpt_shape: Sequence[int] = (1, 3),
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
    """
    import yaml

    k = int(kpt_shape[0])
    flip = list(range(k)) if flip_idx is None else [int(i) for i in flip_idx]
    if sorted(flip) != list(range(k)):
        raise ConfigError(f"flip_idx {flip} is not a permutation of the {k} keypoints")
    data: dict[str, Any] = {}
    for s in splits:
        data[s] = f"images/{s}"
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
    """Read and validate ``data.yaml``: ``names`` becomes a list, ``kpt_shape`` a tuple."""
    from pickpoint.files import read_yaml

    path = Path(path)
    data = read_yaml(path, "data.yaml")
    if not isinstance(data, dict):
        raise FileFormatError(f"{path}: expected a mapping at the top level")
    names = data.get("names")
    if isinstance(names, dict):
        try:
            names = [names[i] for i in sorted(int(k) for k in names)]
        except (ValueError, KeyError):
            raise FileFormatError(f"{path}: field 'names' must map 0..n-1 to names") from None
    if not isinstance(names, list) or not names:
        raise FileFormatError(f"{path}: field 'names' missing or empty")
    data["names"] = [str(n) for n in names]
    kpt = data.get("kpt_shape")
    if kpt is not None:
        if not (
            isinstance(kpt, list | tuple)
            and len(kpt) == 2
            and int(kpt[1]) in (2, 3)
            and int(kpt[0]) >= 0
        ):
            raise FileFormatError(f"{path}: field 'kpt_shape' must be [K, 2 or 3], got {kpt!r}")
        data["kpt_shape"] = (int(kpt[0]), int(kpt[1]))
    return data
