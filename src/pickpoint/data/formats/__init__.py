"""Label formats: YOLO-pose (the training format), COCO keypoints, LabelMe, Pascal VOC.

All converters go through :class:`ImageAnn` / :class:`ObjectAnn` (corner-origin pixels, COCO
visibility 0/1/2), so any pair converts: e.g. LabelMe -> YOLO is
``yolo_pose.write_labels(txt, labelme.load_labelme(json, names, ["p1"]))``. Every reader and
writer validates what it handles (finite geometry inside the image, typed fields) and raises
:class:`pickpoint.errors.FileFormatError` naming file, object and field; ``clip=True`` on a
reader clips instead and counts it in :class:`ClipCounts` (docs/data.md, "Validation and
clipping"). ``pickpoint convert`` (:mod:`pickpoint.data.convert`) does whole folders.
"""

from pickpoint.data.formats.common import (
    ClipCounts,
    ImageAnn,
    ObjectAnn,
    label_to_pixel,
    pixel_to_label,
)

__all__ = ["ClipCounts", "ImageAnn", "ObjectAnn", "label_to_pixel", "pixel_to_label"]
