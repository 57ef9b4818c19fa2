"""Label formats: YOLO-pose (the training format), COCO keypoints, LabelMe, Pascal VOC.

All converters go through :class:`ImageAnn` / :class:`ObjectAnn` (corner-origin pixels, COCO
visibility 0/1/2), so any pair converts: e.g. LabelMe -> YOLO is
``yolo_pose.write_labels(txt, labelme.load_labelme(json, names, ["p1"]))``.
"""

from pickpoint.data.formats.common import ImageAnn, ObjectAnn, label_to_pixel, pixel_to_label

__all__ = ["ImageAnn", "ObjectAnn", "label_to_pixel", "pixel_to_label"]
