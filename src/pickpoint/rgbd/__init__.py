"""The RGB-D core: frames, camera rig, registration, encodings, ROI masks, normals, geometry.

Seed sections implemented here: seed 000 §2.2.1 (depth encoding, 4-channel fusion), seed 002
§2.2.2 (Lab/depth ROI, patches), §2.2.3 (normal-angle image), §2.2.4 (box depth percentile) and
§2.2.5 (1) (the 4-channel CTD input).
"""

from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.ctd import ctd_input
from pickpoint.rgbd.encode import (
    FAR_MM,
    NEAR_MM,
    decode_depth,
    encode_depth,
    fuse_rgbd,
    read_rgbd_png,
    to_network_order,
    write_rgbd_png,
)
from pickpoint.rgbd.frame import RGBDFrame, depth_to_mm, read_color, read_depth, write_depth
from pickpoint.rgbd.geometry import (
    back_project,
    box_depth,
    point_cloud,
    project,
    surface_depth,
    transform_points,
)
from pickpoint.rgbd.normals import normal_angle, normal_angle_image, normals_from_depth
from pickpoint.rgbd.registration import register_depth
from pickpoint.rgbd.roi import (
    LabThresholds,
    depth_mask,
    lab_mask,
    merge_patches,
    rgb_to_lab,
    roi_mask,
    roi_patches,
)

__all__ = [
    "CameraRig",
    "FAR_MM",
    "Intrinsics",
    "LabThresholds",
    "NEAR_MM",
    "RGBDFrame",
    "back_project",
    "box_depth",
    "ctd_input",
    "decode_depth",
    "depth_mask",
    "depth_to_mm",
    "encode_depth",
    "fuse_rgbd",
    "lab_mask",
    "merge_patches",
    "normal_angle",
    "normal_angle_image",
    "normals_from_depth",
    "point_cloud",
    "project",
    "read_color",
    "read_depth",
    "read_rgbd_png",
    "register_depth",
    "rgb_to_lab",
    "roi_mask",
    "roi_patches",
    "surface_depth",
    "to_network_order",
    "transform_points",
    "write_depth",
    "write_rgbd_png",
]
