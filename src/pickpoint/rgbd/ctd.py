"""The 4-channel network input of YOLOv7-tiny-CTD (seed 002 §2.2.5 (1), Fig. 8).

The paper says both that "the depth map [is added] as a separate channel to the color channels in
Lab space" and that the RGB image "is replaced by a 4-channel image by adding the mask map", and
§2.2.3 builds the normal-angle image precisely because raw depth differences across a small fruit
are tiny. We therefore use, in this order:

    0. L (OpenCV 8-bit scaling, L * 255 / 100)
    1. a (+128)
    2. b (+128)
    3. normal-angle code (seed 002 Eq. 9, our reading) inside the cleaned ROI mask, 0 outside

Channel 3 thus carries all three depth-derived signals of the paper at once: the depth window
(through the ROI), the colour ROI, and the surface shape of the fruit. ``fourth`` selects the
alternatives for ablations: ``"normal"`` (unmasked normal angle), ``"mask"`` (ROI as 0/255) or
``"depth"`` (the seed 000 depth code).

The ``ctd`` input encoding of :mod:`pickpoint.rgbd.encodings` is this function with its
defaults (``fourth="masked_normal"``, intrinsics from ``frame.rig``) and the depth range passed
through: the array holds L, a, b, N in this order, which is also the network order (the PNG it
is written to stores b, a, L, N as R, G, B, A, because cv2 writes arrays as BGRA).
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from pickpoint.errors import CalibrationError, ConfigError
from pickpoint.rgbd.camera import Intrinsics
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM, encode_depth
from pickpoint.rgbd.frame import RGBDFrame
from pickpoint.rgbd.normals import normal_angle_image
from pickpoint.rgbd.roi import LabThresholds, roi_mask

__all__ = ["ctd_input"]

Fourth = Literal["masked_normal", "normal", "mask", "depth"]


def ctd_input(
    frame: RGBDFrame,
    intrinsics: Intrinsics | None = None,
    fourth: Fourth = "masked_normal",
    thresholds: LabThresholds | None = None,
    near_mm: float = NEAR_MM,
    far_mm: float = FAR_MM,
    radius: int = 4,
    kernel: int = 5,
) -> np.ndarray:
    """Build the seed 002 input: (H, W, 4) uint8 ``L, a, b, X`` with X chosen by ``fourth``.

    Args:
        frame: the RGB-D frame (registered to colour on the fly if its rig says so).
        intrinsics: colour intrinsics for the normals; defaults to ``frame.rig.color``.
        fourth: content of channel 3, see the module docstring.
    """
    frame = frame.registered()
    if fourth not in ("masked_normal", "normal", "mask", "depth"):
        raise ConfigError(
            f"fourth channel must be masked_normal, normal, mask or depth; got {fourth!r}"
        )
    lab = cv2.cvtColor(frame.color, cv2.COLOR_RGB2Lab)
    if fourth == "depth":
        extra = encode_depth(frame.depth, near_mm, far_mm)
    elif fourth == "mask":
        extra = roi_mask(frame.color, frame.depth, thresholds, near_mm, far_mm, kernel)
        extra = extra.astype(np.uint8) * 255
    else:
        if intrinsics is None:
            if frame.rig is None:
                raise CalibrationError(
                    "ctd_input needs camera intrinsics for the normal-angle channel: give the "
                    "frame a CameraRig or pass intrinsics="
                )
            intrinsics = frame.rig.color
        extra = normal_angle_image(frame.depth, intrinsics, radius)
        if fourth == "masked_normal":
            roi = roi_mask(frame.color, frame.depth, thresholds, near_mm, far_mm, kernel)
            extra = np.where(roi, extra, 0).astype(np.uint8)
    return np.concatenate([lab, extra[..., None]], axis=2)
