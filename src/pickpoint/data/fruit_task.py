"""The single-fruit task of seed 002: one box per visible ripe cherry tomato.

Seed 002 picks individual fruits, not bunches (§1, §2.2.5 (2): "only one type of detection
target"), and the robot takes "the closest and fully exposed one" (§2.4). ``pickpoint synth
--task fruit`` labels the same greenhouse scenes as the bunch task (seed 000) per fruit:

* class 0 ``ripe``: a fruit of ripeness ``red`` whose *centre* lies within the working distance
  (``SynthParams.working_distance_m``, seed 002 §2.2.2: 0.3-1.0 m) and of which at least
  :data:`MIN_VISIBLE_FRACTION` of the unoccluded disc and :data:`MIN_VISIBLE_PX` pixels are
  visible. The box is the tight box of the *visible* pixels (as an annotator draws it).
* every ripe fruit also carries ``fully_exposed`` - at least :data:`FULLY_EXPOSED_FRACTION` of
  its disc is visible - in the ground truth (``raw/<frame>.json``, ``fruits[i].fruit_task``);
  the bars of the shipped model and the harvest order are stated for these;
* unripe (green, orange) fruits are not labelled: seed 002 thresholds Lab for mature fruit
  (§2.2.2) and detects one target type; orange ("turning") fruit does pass the Lab thresholds
  and is a true negative the network must learn.

The visible fraction is ``visible pixels / analytic disc area`` (``FruitLabel.visible_fraction``:
pi (f r / z)^2, exact for a fruit on the optical axis, a slight under-estimate of the projected
area off-axis), so ``fully_exposed`` uses 0.85 rather than 1.0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pickpoint.data.formats.common import ImageAnn, ObjectAnn
from pickpoint.data.synth import FruitLabel, SynthFrame, SynthParams

__all__ = [
    "FRUIT_CLASS_NAMES",
    "FULLY_EXPOSED_FRACTION",
    "MIN_VISIBLE_FRACTION",
    "MIN_VISIBLE_PX",
    "RIPE",
    "FruitTarget",
    "draw_fruit_labels",
    "fruit_annotation",
    "fruit_targets",
]

#: Class names of the fruit task (seed 002 §2.2.5 (2): one target type).
FRUIT_CLASS_NAMES = ("ripe",)
#: The ripeness stage labelled as a target.
RIPE = "red"
#: Share of the analytic disc that must be visible for ``fully_exposed`` (seed 002 §2.4).
FULLY_EXPOSED_FRACTION = 0.85
#: Smallest visible share of a labelled fruit: slivers behind leaves are not annotated.
MIN_VISIBLE_FRACTION = 0.25
#: Smallest number of visible pixels of a labelled fruit (at the frame's resolution).
MIN_VISIBLE_PX = 12


@dataclass(frozen=True)
class FruitTarget:
    """One fruit of a frame as the fruit task sees it.

    ``labelled`` fruits are the training targets; ``reason`` says why another is not (empty when
    labelled). ``fully_exposed`` is meaningful for every visible fruit.
    """

    fruit: FruitLabel
    labelled: bool
    reason: str
    fully_exposed: bool


def fruit_targets(frame: SynthFrame, params: SynthParams) -> list[FruitTarget]:
    """Every fruit of ``frame`` with the rules of the module docstring applied (same order as
    ``frame.labels.fruits``)."""
    lo, hi = params.working_distance_m
    out = []
    for f in frame.labels.fruits:
        z = f.center_xyz_m[2]
        reason = ""
        if f.ripeness != RIPE:
            reason = f"ripeness {f.ripeness} (only {RIPE} is a target)"
        elif not lo <= z <= hi:
            reason = f"centre depth {z:.3f} m outside working distance {lo}-{hi} m"
        elif f.box_xyxy is None or f.visible_px < MIN_VISIBLE_PX:
            reason = f"only {f.visible_px} visible pixels (< {MIN_VISIBLE_PX})"
        elif f.visible_fraction < MIN_VISIBLE_FRACTION:
            reason = f"visible fraction {f.visible_fraction:.2f} < {MIN_VISIBLE_FRACTION}"
        out.append(
            FruitTarget(
                f,
                reason == "",
                reason,
                bool(f.visible_px > 0 and f.visible_fraction >= FULLY_EXPOSED_FRACTION),
            )
        )
    return out


def fruit_annotation(frame: SynthFrame, params: SynthParams) -> ImageAnn:
    """Detection annotation (class 0 ``ripe``, no keypoints) of the labelled fruits."""
    h, w = frame.color.shape[:2]
    objs = [
        ObjectAnn(0, t.fruit.box_xyxy, np.zeros((0, 3)))
        for t in fruit_targets(frame, params)
        if t.labelled
    ]
    return ImageAnn(f"{frame.frame_id}.png", w, h, objs)


def fruit_task_entry(t: FruitTarget) -> dict:
    """The ``fruit_task`` block added to a fruit of the ground-truth JSON."""
    return {"labelled": t.labelled, "reason": t.reason, "fully_exposed": t.fully_exposed}


def draw_fruit_labels(frame: SynthFrame, params: SynthParams | None = None) -> np.ndarray:
    """Colour image with the fruit task's labels: fully exposed ripe fruit in blue (thick),
    partly hidden ripe fruit in aqua, ripe fruit within the working distance left unlabelled
    (slivers) as thin grey boxes, and
    the true 3D centre of each labelled fruit projected as a magenta dot."""
    params = params or SynthParams(width=frame.color.shape[1], height=frame.color.shape[0])
    img = frame.color.copy()
    for t in fruit_targets(frame, params):
        f = t.fruit
        if f.box_xyxy is None or f.visible_px == 0 or f.ripeness != RIPE:
            continue
        x0, y0, x1, y1 = (int(round(v)) for v in f.box_xyxy)
        if not t.labelled:
            if "working distance" in t.reason:
                continue  # far rows: not targets, and drawing them hides the labelled ones
            cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), (150, 150, 150), 1)
            continue
        colour = (30, 90, 255) if t.fully_exposed else (0, 230, 230)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colour, 2 if t.fully_exposed else 1)
        uv = frame.scene.project(np.asarray([f.center_xyz_m]))[0]
        cv2.circle(img, (int(round(uv[0])), int(round(uv[1]))), 2, (255, 0, 255), -1)
    return img
