"""Pascal VOC / LabelImg XML boxes (detection only: VOC has no keypoints).

VOC stores 1-based inclusive integer pixel indices; a box covering pixel columns ``c0..c1``
(0-based) is ``xmin = c0 + 1, xmax = c1 + 1``. In corner-origin coordinates that is
``x0 = xmin - 1, x1 = xmax``. Integer boxes round-trip exactly; fractional ones are rounded.
Reading gives objects whose ``num_keypoints`` keypoints are all unlabelled (v = 0).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pickpoint.data.formats.common import (
    ImageAnn,
    ObjectAnn,
    image_size,
    number,
    safe_file_name,
    validate_image,
    validate_object,
)
from pickpoint.errors import ConfigError, FileFormatError


def rounded_box(box: Sequence[float]) -> tuple[int, int, int, int]:
    """The VOC ``(xmin, ymin, xmax, ymax)`` of a corner-origin box (fractions rounded)."""
    x0, y0, x1, y1 = box
    return round(x0) + 1, round(y0) + 1, round(x1), round(y1)


def to_voc_xml(ann: ImageAnn, names: Sequence[str], depth: int = 3) -> str:
    """VOC XML text for ``ann`` (validated first). Keypoints are not representable and are
    left out; fractional box edges are rounded (:func:`rounded_box`)."""
    ann = validate_image(ann)
    root = ET.Element("annotation")
    ET.SubElement(root, "filename").text = ann.file_name
    size = ET.SubElement(root, "size")
    for tag, val in (("width", ann.width), ("height", ann.height), ("depth", depth)):
        ET.SubElement(size, tag).text = str(int(val))
    for o in ann.objects:
        ob = ET.SubElement(root, "object")
        ET.SubElement(ob, "name").text = names[o.cls]
        ET.SubElement(ob, "pose").text = "Unspecified"
        ET.SubElement(ob, "truncated").text = "0"
        ET.SubElement(ob, "difficult").text = "0"
        bb = ET.SubElement(ob, "bndbox")
        for tag, val in zip(("xmin", "ymin", "xmax", "ymax"), rounded_box(o.box), strict=True):
            ET.SubElement(bb, tag).text = str(int(val))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def _num(text: str | None, at: str, name: str) -> float:
    try:
        v = float((text or "").strip())
    except ValueError:
        raise FileFormatError(f"{at}: <{name}> must be a number, got {text!r}") from None
    return number(v, at, f"<{name}>")


def from_voc_xml(
    text: str,
    names: Sequence[str],
    num_keypoints: int = 1,
    where: str = "<voc>",
    clip: bool = False,
) -> ImageAnn:
    """Parse one VOC XML document (root ``<annotation>``) into an :class:`ImageAnn`.

    ``<size>`` must give positive integer ``<width>`` and ``<height>``; every ``<object>`` a
    ``<name>`` in ``names`` and a numeric ``<bndbox>``, validated like every reader's geometry
    (see :mod:`pickpoint.data.formats.common`). ``<filename>`` is reduced to its file name.
    Errors are :class:`FileFormatError` naming ``where``, ``object[i]`` and the field.
    """
    if not isinstance(text, str):
        raise FileFormatError(f"{where}: expected XML text, got {type(text).__name__}")
    if isinstance(num_keypoints, bool) or not isinstance(num_keypoints, int) or num_keypoints < 0:
        raise ConfigError(f"num_keypoints: expected an integer >= 0, got {num_keypoints!r}")
    try:
        root = ET.fromstring(text)
    except (ET.ParseError, ValueError) as exc:
        raise FileFormatError(f"{where}: not valid XML ({exc})") from None
    if root.tag != "annotation":
        raise FileFormatError(f"{where}: root element must be <annotation>, got <{root.tag}>")
    w = image_size(root.findtext("size/width"), where, "<size><width>", text=True)
    h = image_size(root.findtext("size/height"), where, "<size><height>", text=True)
    fname = root.findtext("filename")
    fname = (
        safe_file_name(fname, where, "<filename>")
        if fname and fname.strip()
        else Path(where).with_suffix(".png").name
        if Path(where).name
        else "image.png"
    )
    ann = ImageAnn(fname, w, h)
    for i, ob in enumerate(root.findall("object")):
        at = f"{where}: object[{i}]"
        name = (ob.findtext("name") or "").strip()
        if name not in names:
            raise FileFormatError(f"{at}: <name> {name!r} not in names {list(names)}")
        if ob.find("bndbox") is None:
            raise FileFormatError(f"{at}: <bndbox> missing")
        xmin, ymin, xmax, ymax = (
            _num(ob.findtext(f"bndbox/{t}"), at, t) for t in ("xmin", "ymin", "xmax", "ymax")
        )
        obj = validate_object(
            ObjectAnn(
                list(names).index(name),
                (xmin - 1, ymin - 1, xmax, ymax),
                np.zeros((num_keypoints, 3)),
            ),
            w,
            h,
            at,
            clip,
            ann.clipped,
        )
        if obj is not None:
            ann.objects.append(obj)
    return ann


def load_voc(
    path: str | Path, names: Sequence[str], num_keypoints: int = 1, clip: bool = False
) -> ImageAnn:
    """Read and validate one VOC XML file (see :func:`from_voc_xml`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FileFormatError(f"{path}: cannot read ({exc})") from None
    return from_voc_xml(text, names, num_keypoints, str(path), clip)
