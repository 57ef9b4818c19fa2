"""``pickpoint check-labels``: find every defect of a YOLO-pose dataset, with file and line.

Checks (each reported as ``path:line: message``, like a compiler):

* wrong column count for the dataset's ``kpt_shape`` (``5 + K * D`` values per line), non-numeric
  or non-finite values;
* class ids that are not integers or are outside ``names``;
* box centre / size or box edges outside [0, 1], non-positive width or height;
* keypoint coordinates outside [0, 1], visibility not in {0, 1, 2}, labelled keypoints
  (v > 0) outside their box;
* duplicate boxes (same class, IoU >= 0.98) within one file;
* label files without an image, images without a label file, and two images with the same
  stem (``f0.png`` and ``f0.jpg`` would share one label file).

A folder that still carries :data:`pickpoint.files.INCOMPLETE_MARKER` (an interrupted
``pickpoint synth`` or ``pickpoint convert``) is refused with a :class:`FileFormatError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pickpoint.errors import ConfigError, FileFormatError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
EPS = 1e-6
DUPLICATE_IOU = 0.98


@dataclass(frozen=True)
class Defect:
    path: str
    line: int  # 1-based; 0 when the defect concerns the whole file
    message: str

    def __str__(self) -> str:
        return (
            f"{self.path}:{self.line}: {self.message}"
            if self.line
            else f"{self.path}: {self.message}"
        )


def _iou(a: Sequence[float], b: Sequence[float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def check_label_file(
    path: Path, kpt_shape: Sequence[int], n_classes: int, shown: str | None = None
) -> list[Defect]:
    """All defects of one label file (``shown``: the path as it appears in messages)."""
    shown = shown or str(path)
    k, d = int(kpt_shape[0]), int(kpt_shape[1])
    expected = 5 + k * d
    out: list[Defect] = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        return [Defect(shown, 0, f"cannot read label file ({exc})")]
    boxes: list[tuple[int, int, tuple[float, float, float, float]]] = []
    for ln, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != expected:
            out.append(
                Defect(
                    shown,
                    ln,
                    f"{len(parts)} columns, expected {expected} for "
                    f"kpt_shape [{k}, {d}] (class + 4 box + {k * d})",
                )
            )
            continue
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            out.append(Defect(shown, ln, f"non-numeric value in {line.strip()!r}"))
            continue
        if any(v != v or v in (float("inf"), float("-inf")) for v in vals):
            out.append(Defect(shown, ln, "NaN or infinite value"))
            continue
        cls = vals[0]
        if cls != int(cls) or not 0 <= cls < n_classes:
            out.append(Defect(shown, ln, f"class id {parts[0]} outside names (0..{n_classes - 1})"))
        cx, cy, w, h = vals[1:5]
        for name, v in (("cx", cx), ("cy", cy), ("w", w), ("h", h)):
            if not -EPS <= v <= 1 + EPS:
                out.append(Defect(shown, ln, f"box {name} = {v} outside [0, 1]"))
        if w <= 0 or h <= 0:
            out.append(Defect(shown, ln, f"box has non-positive size w = {w}, h = {h}"))
        box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
        if min(box) < -EPS or max(box) > 1 + EPS:
            out.append(
                Defect(
                    shown,
                    ln,
                    "box edges "
                    f"({box[0]:.6f}, {box[1]:.6f}, {box[2]:.6f}, {box[3]:.6f}) leave the "
                    "image [0, 1]",
                )
            )
        for j in range(k):
            kp = vals[5 + j * d : 5 + (j + 1) * d]
            x, y = kp[0], kp[1]
            v = kp[2] if d == 3 else (0.0 if x == 0 and y == 0 else 2.0)
            if d == 3 and v not in (0.0, 1.0, 2.0):
                out.append(Defect(shown, ln, f"keypoint {j} visibility {kp[2]} not in 0/1/2"))
                continue
            if not (-EPS <= x <= 1 + EPS and -EPS <= y <= 1 + EPS):
                out.append(Defect(shown, ln, f"keypoint {j} ({x}, {y}) outside [0, 1]"))
            elif v > 0 and not (
                box[0] - EPS <= x <= box[2] + EPS and box[1] - EPS <= y <= box[3] + EPS
            ):
                out.append(Defect(shown, ln, f"keypoint {j} ({x:.6f}, {y:.6f}) outside its box"))
        for ln2, cls2, b2 in boxes:
            if cls2 == cls and _iou(box, b2) >= DUPLICATE_IOU:
                out.append(
                    Defect(
                        shown,
                        ln,
                        f"duplicate box: same class and IoU >= {DUPLICATE_IOU} as line {ln2}",
                    )
                )
                break
        boxes.append((ln, cls, box))
    return out


def parse_kpt_shape(text: str, what: str = "--kpt-shape") -> tuple[int, int]:
    """``"1,3"`` -> ``(1, 3)``; anything else (``abc``, ``1,x``, ``0,3``, ``1,3,5``) raises a
    one-line :class:`ConfigError`."""
    from pickpoint.data.formats.yolo_pose import kpt_shape_of

    try:
        vals = tuple(int(p) for p in str(text).split(","))
    except ValueError:
        raise ConfigError(
            f"{what} {text!r}: expected K,D (keypoints, values per keypoint), e.g. 1,3"
        ) from None
    return kpt_shape_of(vals, f"{what} {text!r}")


def parse_names(text: str, what: str = "--names") -> list[str]:
    """``"a,b"`` -> ``["a", "b"]``; empty or repeated names raise :class:`ConfigError`."""
    names = [n.strip() for n in str(text).split(",")]
    if not all(names) or len(set(names)) != len(names):
        raise ConfigError(f"{what} {text!r}: expected distinct comma-separated names, e.g. a,b")
    return names


def _labels_dir(images_dir: Path) -> Path:
    parts = list(images_dir.parts)
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == "images":
            parts[i] = "labels"
            return Path(*parts)
    return images_dir


def check_dataset(
    root: str | Path, kpt_shape: Sequence[int] | None = None, names: Sequence[str] | None = None
) -> list[Defect]:
    """All defects of the dataset at ``root`` (a folder with ``data.yaml``, or the yaml itself).

    Without a ``data.yaml``, ``kpt_shape`` and ``names`` must be given and every sub-folder of
    ``root/images`` is checked against ``root/labels``.
    """
    from pickpoint.data.formats.yolo_pose import kpt_shape_of, read_data_yaml
    from pickpoint.files import check_complete

    root = Path(root)
    yaml_path = root if root.suffix in (".yaml", ".yml") else root / "data.yaml"
    base = yaml_path.parent
    if base.is_dir():
        check_complete(base)  # an interrupted synth / convert output is refused, not checked
    split_dirs: list[Path] = []
    if yaml_path.is_file():
        data = read_data_yaml(yaml_path)
        names = names or data["names"]
        kpt_shape = kpt_shape or data.get("kpt_shape")
        base = (base / str(data.get("path", "."))).resolve() if data.get("path") else base
        for split in ("train", "val", "test"):
            val = data.get(split)
            if val is None:
                continue
            for v in val if isinstance(val, list) else [val]:
                p = Path(str(v))
                split_dirs.append(p if p.is_absolute() else base / p)
    elif root.is_dir():
        if kpt_shape is None or names is None:
            raise ConfigError(f"{yaml_path}: not found; give kpt_shape and names explicitly")
        img_root = root / "images"
        split_dirs = (
            sorted(p for p in img_root.iterdir() if p.is_dir()) if img_root.is_dir() else []
        )
        if not split_dirs:
            split_dirs = [img_root]
    else:
        raise FileFormatError(f"{root}: no such dataset folder or data.yaml")
    detection = kpt_shape is None and yaml_path.is_file() and data.get("task") == "detect"
    if detection:
        kpt_shape = (0, 3)  # a detection set (pickpoint synth --task fruit): boxes only
    if kpt_shape is None:
        raise ConfigError(
            f"{yaml_path}: field 'kpt_shape' missing (not a pose dataset? a detection set "
            "says task: detect)"
        )
    if not detection:
        kpt_shape = kpt_shape_of(tuple(kpt_shape))
    if not names:
        raise ConfigError(f"{yaml_path}: no class names")
    defects: list[Defect] = []
    for img_dir in dict.fromkeys(split_dirs):
        lab_dir = _labels_dir(img_dir)
        if not img_dir.is_dir():
            defects.append(
                Defect(str(img_dir), 0, "image folder listed in data.yaml does not exist")
            )
            continue
        images: dict[str, Path] = {}
        for p in sorted(img_dir.iterdir()):
            if p.suffix.lower() not in IMAGE_EXTS:
                continue
            if p.stem in images:
                defects.append(
                    Defect(
                        str(p),
                        0,
                        f"same stem as {images[p.stem].name}: both would use the label file "
                        f"{lab_dir / (p.stem + '.txt')}",
                    )
                )
                continue
            images[p.stem] = p
        labels = {p.stem: p for p in sorted(lab_dir.glob("*.txt"))} if lab_dir.is_dir() else {}
        for stem, p in images.items():
            if stem not in labels:
                defects.append(
                    Defect(
                        str(p),
                        0,
                        f"image without a label file (expected {lab_dir / (stem + '.txt')})",
                    )
                )
        for stem, p in labels.items():
            if stem not in images:
                defects.append(Defect(str(p), 0, f"label file without an image in {img_dir}"))
            defects.extend(check_label_file(p, kpt_shape, len(names)))
    return defects
