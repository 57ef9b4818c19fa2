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

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.errors import FileFormatError


def to_voc_xml(ann: ImageAnn, names: Sequence[str], depth: int = 3) -> str:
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
        x0, y0, x1, y1 = o.box
        for tag, val in (
            ("xmin", round(x0) + 1),
            ("ymin", round(y0) + 1),
            ("xmax", round(x1)),
            ("ymax", round(y1)),
        ):
            ET.SubElement(bb, tag).text = str(int(val))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def from_voc_xml(
    text: str, names: Sequence[str], num_keypoints: int = 1, where: str = "<voc>"
) -> ImageAnn:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise FileFormatError(f"{where}: not valid XML ({exc})") from None
    try:
        w = int(root.findtext("size/width"))
        h = int(root.findtext("size/height"))
    except (TypeError, ValueError):
        raise FileFormatError(f"{where}: <size><width>/<height> missing or not integers") from None
    ann = ImageAnn(root.findtext("filename") or Path(where).with_suffix(".png").name, w, h)
    for i, ob in enumerate(root.findall("object")):
        name = ob.findtext("name")
        if name not in names:
            raise FileFormatError(f"{where}: object[{i}] name {name!r} not in names {list(names)}")
        try:
            xmin, ymin, xmax, ymax = (
                float(ob.findtext(f"bndbox/{t}")) for t in ("xmin", "ymin", "xmax", "ymax")
            )
        except (TypeError, ValueError):
            raise FileFormatError(f"{where}: object[{i}] bndbox needs numeric xmin..ymax") from None
        ann.objects.append(
            ObjectAnn(
                list(names).index(name),
                (xmin - 1, ymin - 1, xmax, ymax),
                np.zeros((num_keypoints, 3)),
            )
        )
    return ann


def load_voc(path: str | Path, names: Sequence[str], num_keypoints: int = 1) -> ImageAnn:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise FileFormatError(f"{path}: cannot read ({exc})") from None
    return from_voc_xml(text, names, num_keypoints, str(path))
