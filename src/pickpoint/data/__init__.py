"""Training data: synthetic RGB-D scenes with exact labels and the dataset tooling.

* :mod:`pickpoint.data.synth` — procedural greenhouse scenes (seed 000 §2.1), renderer, labels;
* :mod:`pickpoint.data.writer` — ``pickpoint synth``: Ultralytics pose dataset + raw ground truth
  (with :mod:`~pickpoint.data.ground_truth`, :mod:`~pickpoint.data.contact_sheet` and
  :mod:`~pickpoint.data.output`, the marked-incomplete output folder);
* :mod:`pickpoint.data.formats` — YOLO-pose, COCO keypoints, LabelMe (seed 001 §2.2), Pascal VOC;
* :mod:`pickpoint.data.augment` — offline x5 (seed 000 §2.1.2) and x7 (seed 001 §2.3) sets;
* :mod:`pickpoint.data.split` — 8:1:1 splits by source image;
* :mod:`pickpoint.data.check` — ``pickpoint check-labels``;
* :mod:`pickpoint.data.convert` — ``pickpoint convert`` (LabelMe, COCO, VOC <-> YOLO-pose).

See docs/data.md.
"""
