"""The robot poses file of a hand-eye calibration: one gripper pose per image (seed 002 §2.3).

Seed 002 §2.3 moves the eye-in-hand camera "to different viewing angles and distances" over a
fixed board; hand-eye calibration then needs, for every image, the pose the robot reported when it
was taken: ``T_base_gripper``, the gripper (flange or TCP, whichever the robot reports) in the
robot base, metres. This module reads and writes that file; docs/hand-eye.md shows examples.

Records, one per image:

* ``name``: the image file stem (``view_003`` for ``view_003.png``), text, unique;
* ``x, y, z``: the gripper's position in the base, metres (or millimetres, see ``units``);
* the rotation, exactly one of
    - ``qx, qy, qz, qw``: unit quaternion, scalar last (ROS order); a norm within 1e-3 of 1 is
      normalised, anything else refused;
    - ``rx, ry, rz``: rotation vector (axis times angle, radians; UR's ``getActualTCPPose``);
    - ``T_base_gripper``: the whole 4x4 matrix instead of ``x, y, z`` and a rotation (JSON/YAML).

Layouts, chosen by the file's suffix:

* ``.csv``: a header row naming the columns (``name,x,y,z,qx,qy,qz,qw`` or
  ``name,x,y,z,rx,ry,rz``; any order; an empty cell is an absent field, so one file may mix
  both rotation forms row by row). Lines starting with ``#`` before the header are comments;
  ``# units: mm`` among them declares millimetres.
* ``.json``, ``.yaml``/``.yml``: ``{"units": "m", "rotation": "quaternion", "poses": [{"name":
  "view_000", "x": ..., "qw": ...}, ...]}``, or a bare list of records (then units are metres).
  ``units`` is ``m`` (default) or ``mm``; ``rotation`` (optional) is ``quaternion``, ``rotvec``
  or ``matrix`` and, when given, every record must use that form; ``description`` is free text.

Units: a translation longer than 5 m (``MAX_TRANSLATION_M``) where metres are expected is refused
as millimetres; with ``units: mm`` declared every translation is divided by 1000, and a file
whose longest translation is under 10 mm is refused as metres mislabelled as millimetres.

Errors: :class:`~pickpoint.errors.FileFormatError` when the file cannot be read as CSV/JSON/YAML;
:class:`~pickpoint.errors.CalibrationError` for everything about its content, naming the file,
the record (``line N`` of a CSV, ``poses[i]`` of JSON/YAML, with its name) and the field.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pickpoint.errors import CalibrationError, FileFormatError
from pickpoint.rgbd._parse import as_number, short
from pickpoint.rgbd.transforms import MAX_TRANSLATION_M, check_rigid_transform

__all__ = [
    "QUATERNION_NORM_TOL",
    "ROTATION_FORMS",
    "match_poses",
    "pose_from_record",
    "read_poses",
    "write_poses",
]

#: Largest accepted ``| |q| - 1 |`` of a quaternion; within it the quaternion is normalised.
QUATERNION_NORM_TOL = 1e-3
#: Field names of each rotation form.
ROTATION_FORMS: dict[str, tuple[str, ...]] = {
    "quaternion": ("qx", "qy", "qz", "qw"),
    "rotvec": ("rx", "ry", "rz"),
    "matrix": ("T_base_gripper",),
}
_FORM_NAMES = {"quaternion": "a quaternion", "rotvec": "a rotation vector", "matrix": "a 4x4"}
_TRANSLATION = ("x", "y", "z")
_UNITS = {"m": 1.0, "mm": 1e-3}
_TOP_KEYS = ("units", "rotation", "poses", "description")
#: Under ``units: mm``, a longest translation below this (mm) means metres were written.
_MIN_MM = 10.0


def _form_of(record: Mapping[str, Any], where: str) -> str:
    """Which rotation form ``record`` uses; refuses none, both, or unknown fields."""
    allowed = {"name", *_TRANSLATION, *(f for fs in ROTATION_FORMS.values() for f in fs)}
    unknown = [k for k in record if k not in allowed]
    if unknown:
        raise CalibrationError(
            f"{where}: unknown field {unknown[0]!r}; expected name, x, y, z and either qx, qy, "
            "qz, qw (quaternion) or rx, ry, rz (rotation vector), or a 4x4 T_base_gripper"
        )
    present = [form for form, fs in ROTATION_FORMS.items() if any(f in record for f in fs)]
    if len(present) > 1:
        what = " and ".join(f"{_FORM_NAMES[f]} ({', '.join(ROTATION_FORMS[f])})" for f in present)
        raise CalibrationError(f"{where} gives both {what}; give exactly one rotation")
    if not present:
        raise CalibrationError(
            f"{where} has no rotation; expected qx, qy, qz, qw (quaternion) or rx, ry, rz "
            "(rotation vector), or a 4x4 T_base_gripper"
        )
    return present[0]


def _finite(value: Any, field: str) -> float:
    x = as_number(value, field)
    if not math.isfinite(x):
        raise CalibrationError(f"{field} is {x}, expected a finite number")
    return x


def pose_from_record(record: Any, where: str, units: str = "m") -> np.ndarray:
    """(4, 4) ``T_base_gripper`` in metres from one record (module docstring; ``name`` ignored).

    Args:
        record: mapping with ``x, y, z`` and a quaternion or rotation vector, or a 4x4
            ``T_base_gripper``.
        where: how the record is named in errors, e.g. ``"poses.csv: line 5 'view_003'"``.
        units: ``"m"`` or ``"mm"`` (translations are divided by 1000).

    Raises:
        CalibrationError: missing/unknown fields, non-numeric or non-finite values, both or no
            rotation forms, a quaternion far from unit norm, a rotation vector in degrees, a
            matrix that is not a rigid motion, or metres exceeded (millimetres undeclared).
    """
    if not isinstance(record, Mapping):
        raise CalibrationError(f"{where} must be a mapping of fields, got {short(record)}")
    form = _form_of(record, where)
    scale = _UNITS[units]
    if form == "matrix":
        extra = [k for k in (*_TRANSLATION,) if k in record]
        if extra:
            raise CalibrationError(
                f"{where} gives both T_base_gripper and {extra[0]!r}; the 4x4 holds the "
                "translation already"
            )
        T = check_rigid_transform(record["T_base_gripper"], f"{where} T_base_gripper", None)
        T[:3, 3] *= scale
    else:
        fields = (*_TRANSLATION, *ROTATION_FORMS[form])
        missing = [f for f in fields if f not in record]
        if missing:
            raise CalibrationError(
                f"{where} is missing field {missing[0]!r}; a {form} pose needs {', '.join(fields)}"
            )
        v = {f: _finite(record[f], f"{where} field {f!r}") for f in fields}
        T = np.eye(4)
        T[:3, 3] = [v["x"] * scale, v["y"] * scale, v["z"] * scale]
        if form == "quaternion":
            q = np.array([v["qx"], v["qy"], v["qz"], v["qw"]])
            norm = float(np.linalg.norm(q))
            if abs(norm - 1.0) > QUATERNION_NORM_TOL:
                raise CalibrationError(
                    f"{where}: quaternion (qx, qy, qz, qw) = {q.tolist()} has norm {norm:.6f}, "
                    f"expected a unit quaternion (within {QUATERNION_NORM_TOL:g} of 1)"
                )
            T[:3, :3] = Rotation.from_quat(q / norm).as_matrix()
        else:
            rv = np.array([v["rx"], v["ry"], v["rz"]])
            if np.linalg.norm(rv) > 2.0 * math.pi:
                raise CalibrationError(
                    f"{where}: rotation vector {rv.tolist()} turns by {np.linalg.norm(rv):.1f} "
                    "rad, more than a full turn: degrees given where radians are expected?"
                )
            T[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    t = float(np.linalg.norm(T[:3, 3]))
    if t > MAX_TRANSLATION_M:
        raise CalibrationError(
            f"{where}: the gripper is {t:.1f} m from the base (> {MAX_TRANSLATION_M:g} m in "
            f"{'metres' if units == 'm' else 'metres after converting mm'}): millimetres given "
            "where metres are expected? declare units: mm or convert"
        )
    return T


def _read_csv(path: Path) -> tuple[dict[str, Any], list[tuple[str, Any]]]:
    """Header fields (``units``) and ``(label, record)`` per data line, empty cells left out."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise FileFormatError(f"{path}: robot poses file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read the robot poses file ({exc})") from None
    header: dict[str, Any] = {}
    columns: list[str] | None = None
    records: list[tuple[str, Any]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if columns is None and line.lstrip().startswith("#"):
            key, sep, value = line.lstrip().lstrip("#").partition(":")
            if sep and key.strip().lower() == "units":
                header["units"] = value.strip()
            continue
        cells = [c.strip() for c in next(csv.reader([line]))]
        if columns is None:
            if "name" not in cells:
                hint = "; columns must be separated by commas" if len(cells) == 1 else ""
                raise FileFormatError(
                    f"{path}: line {number} must be a header naming the columns (name, x, y, z, "
                    f"then qx, qy, qz, qw or rx, ry, rz), got {short(line)}{hint}"
                )
            twice = [c for c in cells if c and cells.count(c) > 1]
            if twice:
                raise FileFormatError(
                    f"{path}: line {number} names the column {twice[0]!r} twice; each column once"
                )
            columns = cells
            continue
        if len(cells) != len(columns):
            raise FileFormatError(
                f"{path}: line {number} has {len(cells)} cells, the header {len(columns)}"
            )
        records.append((f"line {number}", {c: v for c, v in zip(columns, cells, strict=True) if v}))
    return header, records


def _read_mapping(path: Path) -> tuple[dict[str, Any], list[tuple[str, Any]]]:
    from pickpoint.files import read_structured_file

    data = read_structured_file(path, "robot poses file")
    if data is None:
        return {}, []
    if isinstance(data, list):
        return {}, [(f"poses[{i}]", r) for i, r in enumerate(data)]
    if not isinstance(data, dict):
        raise CalibrationError(
            f"{path}: expected a mapping with 'poses' or a list of poses, got {short(data)}"
        )
    unknown = [k for k in data if k not in _TOP_KEYS]
    if unknown:
        raise CalibrationError(
            f"{path}: unknown top-level field {unknown[0]!r}; expected {', '.join(_TOP_KEYS)}"
        )
    poses = data.get("poses")
    if poses is not None and not isinstance(poses, list):
        raise CalibrationError(f"{path}: 'poses' must be a list of records, got {short(poses)}")
    header = {k: data[k] for k in ("units", "rotation") if k in data}
    return header, [(f"poses[{i}]", r) for i, r in enumerate(poses or [])]


def read_poses(path: str | Path) -> dict[str, np.ndarray]:
    """Read a robot poses file (module docstring) into ``{name: (4, 4) T_base_gripper}``.

    Returns:
        dict in file order, each value a float64 (4, 4) rigid transform in metres.

    Raises:
        FileFormatError: missing, unreadable, or not valid CSV/JSON/YAML.
        CalibrationError: empty, bad ``units``/``rotation``, a bad record (see
            :func:`pose_from_record`), a missing or duplicate name.

    Example:
        >>> import tempfile, pathlib
        >>> p = pathlib.Path(tempfile.mkdtemp()) / "poses.csv"
        >>> _ = p.write_text("name,x,y,z,qx,qy,qz,qw\\nview_000,0.4,0,0.3,0,0,0,1\\n")
        >>> read_poses(p)["view_000"][:3, 3].tolist()
        [0.4, 0.0, 0.3]
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".json", ".yaml", ".yml"):
        raise FileFormatError(
            f"{path}: unknown robot poses file type {suffix or '(none)'!r}; expected .csv, "
            ".json, .yaml or .yml"
        )
    header, records = _read_csv(path) if suffix == ".csv" else _read_mapping(path)
    units = str(header.get("units", "m")).strip().lower()
    if units not in _UNITS:
        raise CalibrationError(
            f"{path}: units {header.get('units')!r} is not supported; expected m or mm"
        )
    rotation = header.get("rotation")
    if rotation is not None and rotation not in ROTATION_FORMS:
        raise CalibrationError(
            f"{path}: rotation {rotation!r} is not one of {', '.join(ROTATION_FORMS)}"
        )
    if not records:
        raise CalibrationError(f"{path}: no poses; expected one record per calibration image")
    poses: dict[str, np.ndarray] = {}
    for label, record in records:
        if not isinstance(record, Mapping):
            raise CalibrationError(
                f"{path}: {label} must be a mapping of fields (name, x, y, z, ...), got "
                f"{short(record)}"
            )
        name = record.get("name")
        where = f"{path}: {label}" + (f" {name!r}" if name is not None else "")
        if not isinstance(name, str) or not name.strip():
            raise CalibrationError(
                f"{where} needs a 'name' (the image file stem as text, e.g. 'view_003'), got "
                f"{short(name)}"
            )
        if name in poses:
            first = records[list(poses).index(name)][0]
            raise CalibrationError(f"{where}: duplicate name {name!r} (also at {first})")
        if rotation is not None and rotation != _form_of(record, where):
            raise CalibrationError(
                f"{where} does not give a {rotation} ({', '.join(ROTATION_FORMS[rotation])}) "
                f"as the file's 'rotation: {rotation}' declares"
            )
        poses[name] = pose_from_record(record, where, units)
    if units == "mm":
        longest = 1e3 * max(float(np.linalg.norm(T[:3, 3])) for T in poses.values())
        if longest < _MIN_MM:
            raise CalibrationError(
                f"{path}: units: mm is declared but the longest translation is {longest:.3f} mm: "
                "metres given where millimetres are declared? use units: m"
            )
    return poses


def _fmt(x: float) -> str:
    return repr(float(x))


def write_poses(
    path: str | Path, poses: Mapping[str, np.ndarray], rotation: str = "quaternion"
) -> Path:
    """Write ``{name: (4, 4) T_base_gripper}`` (metres) as a poses file :func:`read_poses` reads.

    Args:
        path: ``.csv``, ``.json``, ``.yaml`` or ``.yml``.
        poses: name -> rigid transform, metres.
        rotation: ``"quaternion"``, ``"rotvec"``, or ``"matrix"`` (JSON/YAML only).
    """
    import json

    import yaml

    path = Path(path)
    suffix = path.suffix.lower()
    if rotation not in ROTATION_FORMS or (rotation == "matrix" and suffix == ".csv"):
        choices = "quaternion, rotvec" + (", matrix" if suffix != ".csv" else "")
        raise CalibrationError(f"rotation {rotation!r} cannot be written to {path}; use {choices}")
    records: list[dict[str, Any]] = []
    for name, T in poses.items():
        T = check_rigid_transform(T, f"pose {name!r} T_base_gripper")
        rec: dict[str, Any] = {"name": str(name)}
        if rotation == "matrix":
            rec["T_base_gripper"] = T.tolist()
        else:
            rec.update(zip(_TRANSLATION, T[:3, 3].tolist(), strict=True))
            rot = Rotation.from_matrix(T[:3, :3])
            values = rot.as_quat() if rotation == "quaternion" else rot.as_rotvec()
            rec.update(zip(ROTATION_FORMS[rotation], values.tolist(), strict=True))
        records.append(rec)
    if suffix == ".csv":
        columns = ["name", *_TRANSLATION, *ROTATION_FORMS[rotation]]
        lines = ["# units: m", ",".join(columns)]
        lines += [",".join([r["name"], *(_fmt(r[c]) for c in columns[1:])]) for r in records]
        text = "\n".join(lines) + "\n"
    elif suffix in (".json", ".yaml", ".yml"):
        doc = {"units": "m", "rotation": rotation, "poses": records}
        text = (
            json.dumps(doc, indent=2) if suffix == ".json" else yaml.safe_dump(doc, sort_keys=False)
        )
    else:
        raise FileFormatError(f"{path}: cannot write poses as {suffix!r}; use .csv, .json, .yaml")
    path.write_text(text, encoding="utf-8")
    return path


def match_poses(
    poses: Mapping[str, np.ndarray], image_names: Sequence[str | Path]
) -> list[np.ndarray]:
    """Pair images with their robot poses by name, in the images' order.

    Args:
        poses: ``{name: (4, 4) T_base_gripper}`` from :func:`read_poses`.
        image_names: image files or stems (``view_003.png``, ``calib/view_003.png`` or
            ``view_003``); the stem is the key.

    Returns:
        one (4, 4) ``T_base_gripper`` per image, aligned with ``image_names``.

    Raises:
        CalibrationError: two images with one stem, or the sets differ (the message lists the
            images without a pose and the poses without an image).
    """
    stems = [Path(str(n)).stem if Path(str(n)).suffix else str(n) for n in image_names]
    seen: dict[str, int] = {}
    for k, s in enumerate(stems):
        if s in seen:
            raise CalibrationError(
                f"images {seen[s]} and {k} share the name {s!r}; each image needs its own pose"
            )
        seen[s] = k
    no_pose = [s for s in stems if s not in poses]
    no_image = [p for p in poses if p not in seen]
    if no_pose or no_image:
        raise CalibrationError(
            f"{len(stems)} images but {len(poses)} robot poses, and their names differ: images "
            f"without a pose: {no_pose[:10] or 'none'}; poses without an image: "
            f"{no_image[:10] or 'none'}"
        )
    return [poses[s] for s in stems]
