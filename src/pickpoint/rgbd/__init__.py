"""The RGB-D core: frames, camera rig, registration, encodings, ROI masks, normals, geometry.

Seed sections implemented here: seed 000 §2.2.1 (depth encoding, 4-channel fusion), seed 002
§2.2.2 (Lab/depth ROI, patches), §2.2.3 (normal-angle image), §2.2.4 (box depth percentile) and
§2.2.5 (1) (the 4-channel CTD input). The network input encodings (``rgb``, ``bgrd``,
``ctd``) live in a registry (:mod:`pickpoint.rgbd.encodings`) that model configs name. Trust:
every user transform is checked by ``check_rigid_transform``, every image's declared size by
``read_image`` before decoding, and 4-channel PNGs carry a marker naming their encoding
(``is_rgbd_png``).
"""

from pickpoint.rgbd.camera import CameraRig, Intrinsics
from pickpoint.rgbd.ctd import ctd_input
from pickpoint.rgbd.encode import (
    FAR_MM,
    NEAR_MM,
    UnmarkedRGBDWarning,
    decode_depth,
    encode_depth,
    fuse_rgbd,
    is_rgbd_png,
    read_rgbd_png,
    rgbd_png_marker,
    to_network_order,
    write_rgbd_png,
)
from pickpoint.rgbd.encodings import (
    Encoding,
    encoding_names,
    encoding_of_cfg,
    encoding_of_model,
    get_encoding,
    read_encoded_image,
    register_encoding,
    write_encoded_image,
)
from pickpoint.rgbd.frame import RGBDFrame, depth_to_mm, read_color, read_depth, write_depth
from pickpoint.rgbd.fruit import (
    FRUIT_METHODS,
    ClassnessTerms,
    FruitGeometry,
    classness,
    classness_terms,
    fruit_geometry,
)
from pickpoint.rgbd.geometry import (
    back_project,
    box_depth,
    point_cloud,
    project,
    surface_depth,
    transform_points,
)
from pickpoint.rgbd.images import MAX_PIXELS, MAX_PIXELS_ENV, image_size, max_pixels, read_image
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
from pickpoint.rgbd.transforms import check_rigid_transform, load_hand_eye

__all__ = [
    "FRUIT_METHODS",
    "CameraRig",
    "ClassnessTerms",
    "FruitGeometry",
    "classness",
    "classness_terms",
    "fruit_geometry",
    "Encoding",
    "FAR_MM",
    "Intrinsics",
    "LabThresholds",
    "MAX_PIXELS",
    "MAX_PIXELS_ENV",
    "NEAR_MM",
    "RGBDFrame",
    "UnmarkedRGBDWarning",
    "back_project",
    "box_depth",
    "check_rigid_transform",
    "ctd_input",
    "decode_depth",
    "depth_mask",
    "depth_to_mm",
    "encode_depth",
    "encoding_names",
    "encoding_of_cfg",
    "encoding_of_model",
    "fuse_rgbd",
    "get_encoding",
    "image_size",
    "is_rgbd_png",
    "lab_mask",
    "load_hand_eye",
    "max_pixels",
    "merge_patches",
    "normal_angle",
    "normal_angle_image",
    "normals_from_depth",
    "point_cloud",
    "project",
    "read_color",
    "read_depth",
    "read_encoded_image",
    "read_image",
    "read_rgbd_png",
    "register_depth",
    "register_encoding",
    "rgb_to_lab",
    "rgbd_png_marker",
    "roi_mask",
    "roi_patches",
    "surface_depth",
    "to_network_order",
    "transform_points",
    "write_depth",
    "write_encoded_image",
    "write_rgbd_png",
]
