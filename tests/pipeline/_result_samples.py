"""Hand-built harvest results shared by the result, schema and fuzz tests."""

import numpy as np

from pickpoint.pipeline import HarvestResult

nan = np.nan
NAMES = {0: "pickable", 1: "non-pickable"}
POINTS = ("cut", "grasp_1", "grasp_2", "grasp_3")
# pycocotools.mask.encode of a 480 x 640 mask with rows 10:80, columns 10:50 set (target 0's box)
RLE_0 = {
    "size": [480, 640],
    "counts": "Zf4V2j<" + "0" * 77 + "fad8",
}


def uncompressed_rle(mask: np.ndarray) -> dict:
    """COCO uncompressed RLE (column-major runs, starting with background)."""
    flat = np.asarray(mask, bool).ravel(order="F")
    edges = np.flatnonzero(np.diff(flat.astype(np.int8))) + 1
    bounds = np.concatenate([[0], edges, [flat.size]])
    runs = np.diff(bounds).tolist()
    if flat[0]:
        runs = [0, *runs]
    return {"size": list(mask.shape), "counts": runs}


def box_mask(xyxy, shape=(480, 640)) -> np.ndarray:
    m = np.zeros(shape, bool)
    x0, y0, x1, y1 = (int(v) for v in xyxy)
    m[y0:y1, x0:x1] = True
    return m


def single_point_result() -> HarvestResult:
    """The one-point result of the StarBL-YOLO pipeline (what a v1 result was)."""
    return HarvestResult.from_single_point(
        class_id=[0, 1, 0],
        confidence=[0.9, 0.8, 0.7],
        xyxy=[[10, 10, 50, 80], [100, 20, 160, 90], [200, 30, 240, 100]],
        pick_xy=[[30, 12], [nan, nan], [220, 33]],
        pick_confidence=[0.95, nan, 0.9],
        depth_m=[0.55, 0.6, 0.5],
        xyz_camera=[[0.1, -0.2, 0.55], [nan, nan, nan], [0.2, -0.2, 0.5]],
        xyz_base=[[0.5, 0.1, 1.0], [nan, nan, nan], [0.6, 0.1, 1.0]],
        distance_m=[0.59, nan, 0.57],
        order=[1, -1, 0],
        names=dict(NAMES),
        frame_id="f1",
        model="starbl-yolo-synth",
        image_size=(640, 480),
        dropped_out_of_range=2,
        timings_ms={"model": 12.5},
    )


def multi_point_result(primary: str = "cut") -> HarvestResult:
    """Three targets with a cut point and three grasp points (seed 001 style), some missing;
    every known attribute, two user extensions, one cluster and yield counts."""
    xy = np.array(
        [
            [[30, 12], [20, 40], [40, 40], [nan, nan]],  # grasp_3 hidden
            [[nan, nan]] * 4,  # non-pickable: no points at all
            [[220, 33], [210, 60], [230, 60], [220, 90]],
        ],
        np.float32,
    )
    conf = np.where(np.isfinite(xy[..., 0]), 0.9, nan).astype(np.float32)
    depth = np.where(np.isfinite(xy[..., 0]), 0.55, nan).astype(np.float32)
    depth[1, 0] = 0.6  # the box depth where the primary point is missing (StarBL)
    cam = np.where(np.isfinite(xy[..., :1]), np.array([0.1, -0.2, 0.55]), nan)
    cam[2] += [0.1, 0.0, -0.05]
    base = cam + [0.4, 0.3, 0.45]
    return HarvestResult(
        class_id=[0, 1, 0],
        confidence=[0.9, 0.8, 0.7],
        xyxy=[[10, 10, 50, 80], [100, 20, 160, 90], [200, 30, 240, 100]],
        points_xy=xy,
        points_conf=conf,
        points_depth_m=depth,
        points_xyz_camera=cam,
        points_xyz_base=base,
        distance_m=[0.59, nan, 0.57],
        order=[1, -1, 0],
        point_names=POINTS,
        primary_point=primary,
        attributes={
            "ripeness": [2, 0, 1],
            "diameter_m": [0.024, nan, 0.021],
            "gripper_opening_m": [0.03, nan, 0.028],
            "cluster_id": [0, -1, 0],
            "pickable_score": [0.9, 0.1, 0.8],
            "mask_rle": [RLE_0, None, uncompressed_rle(box_mask([200, 30, 240, 100]))],
            "x_stalk_angle_deg": [12.5, nan, -3.0],
            "x_votes": [[1, 2], [0, 0], [3, 1]],
        },
        ripeness_names=("green", "turning", "red"),
        names=dict(NAMES),
        frame_id="f2",
        model="yolo-tmppd-synth",
        method="tmppd",
        image_size=(640, 480),
        counts={"unripe": 3, "ripe": 2},
        clusters=[{"id": 0, "members": [0, 2], "xyz_base": [0.55, 0.1, 1.0]}],
        dropped_out_of_range=1,
        timings_ms={"model": 12.5, "post": 0.75},
    )


def v1_document() -> dict:
    """A ``pickpoint.harvest_result/1`` document exactly as the first release's ``to_dict``
    wrote it for :func:`single_point_result` (NaN as null, confidences as float32 values)."""
    f = lambda v: float(np.float32(v))  # noqa: E731 - v1 wrote float32 values as float
    return {
        "schema": "pickpoint.harvest_result/1",
        "frame_id": "f1",
        "model": "starbl-yolo-synth",
        "image_size": [640, 480],
        "names": {"0": "pickable", "1": "non-pickable"},
        "pickable_ids": [0],
        "dropped_out_of_range": 2,
        "timings_ms": {"model": 12.5},
        "conventions": {
            "xy": "pixels, origin at the image's top-left corner",
            "xyz": "metres; camera optical frame x right, y down, z forward",
        },
        "targets": [
            {
                "class_id": 0, "class_name": "pickable", "pickable": True,
                "confidence": f(0.9), "xyxy": [10.0, 10.0, 50.0, 80.0],
                "pick_xy": [30.0, 12.0], "pick_confidence": f(0.95), "depth_m": f(0.55),
                "xyz_camera": [0.1, -0.2, 0.55], "xyz_base": [0.5, 0.1, 1.0],
                "distance_m": f(0.59), "order": 1,
            },
            {
                "class_id": 1, "class_name": "non-pickable", "pickable": False,
                "confidence": f(0.8), "xyxy": [100.0, 20.0, 160.0, 90.0],
                "pick_xy": [None, None], "pick_confidence": None, "depth_m": f(0.6),
                "xyz_camera": [None, None, None], "xyz_base": [None, None, None],
                "distance_m": None, "order": -1,
            },
            {
                "class_id": 0, "class_name": "pickable", "pickable": True,
                "confidence": f(0.7), "xyxy": [200.0, 30.0, 240.0, 100.0],
                "pick_xy": [220.0, 33.0], "pick_confidence": f(0.9), "depth_m": f(0.5),
                "xyz_camera": [0.2, -0.2, 0.5], "xyz_base": [0.6, 0.1, 1.0],
                "distance_m": f(0.57), "order": 0,
            },
        ],
    }  # fmt: skip
