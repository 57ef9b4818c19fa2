"""The MuJoCo world of one acquisition, built from the scene graph that ``pickpoint synth``
renders (docs/robot.md, "The world of an acquisition").

The camera image and the physics come from the same scene: the renderer of
:mod:`pickpoint.data.synth` draws the frame the detector sees, and :func:`scene_world` turns the
same :class:`~pickpoint.data.synth.scene.Scene` into a :class:`~.mujoco_world.HarvestWorld`,
in the robot base frame through ``T_base_camera``:

* **Fruits** (every ripeness: green and orange fruits are obstacles a finger can hit) become
  :class:`SimFruit` spheres on a pedicel constraint, with the label's centre and radius;
* **stems, peduncles, rachises and petioles** (the scene's capsules) become static
  :class:`SimStem` capsules; pedicels and calyces are left out - the pedicel is the fruit's
  constraint, and a calyx sits on its own fruit;
* **leaflets** (curved blades, :class:`~pickpoint.data.synth.scene.Leaflet`) become 6 x 2 thin
  :class:`SimLeaf` boxes following the blade's droop and curl, 2 mm thick, each as wide as the
  narrowest part of the renderer's ovate outline over the middle half of its segment
  (serration left out): the boxes lie (nearly) inside the blade the camera sees.

Only what lies within ``radius_m`` of the target is built (the hand cannot reach the rest), which
keeps each world small. :func:`depth_points_base` gives the planner the same frame's depth image
as a point cloud in the base frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from pickpoint.data.synth.scene import FRUIT, KIND_NAMES, LEAF, PEDUNCLE, PETIOLE, RACHIS, STEM
from pickpoint.rgbd.geometry import point_cloud
from pickpoint.robot.sim.mujoco_world import SimFruit, SimLeaf, SimStem

__all__ = ["SceneObjects", "scene_objects", "depth_points_base"]

#: Capsule kinds built as static obstacles.
OBSTACLE_CAPSULE_KINDS = (STEM, PEDUNCLE, RACHIS, PETIOLE)
#: Picture colours of the fruits by ripeness (RGBA).
_RIPENESS_RGBA = {"red": (0.8, 0.1, 0.08, 1.0), "orange": (0.95, 0.5, 0.1, 1.0),
                  "green": (0.35, 0.65, 0.2, 1.0)}  # fmt: skip
#: Leaflet patches: segments along the midrib x strips across, and the box half thickness (m).
_SEG, _STRIPS, _HALF_THICK = 6, 2, 0.001


class SceneObjects:
    """What :func:`scene_objects` found near a point.

    Attributes:
        fruits: the :class:`SimFruit` list (world index order).
        fruit_inst: for each, the scene instance id of the fruit (to map labels to bodies).
        leaves: :class:`SimLeaf` boxes; stems: :class:`SimStem` capsules.
        kinds: count of each built kind by name (for the log).
    """

    def __init__(self) -> None:
        self.fruits: list[SimFruit] = []
        self.fruit_inst: list[int] = []
        self.leaves: list[SimLeaf] = []
        self.stems: list[SimStem] = []
        self.kinds: dict[str, int] = {}


def _to_base(T: np.ndarray, p) -> np.ndarray:
    return T[:3, :3] @ np.asarray(p, dtype=np.float64) + T[:3, 3]


def _leaflet_boxes(lf, T: np.ndarray) -> list[SimLeaf]:
    """The blade of one leaflet (scene.Leaflet's surface, camera frame) as thin boxes in the
    base frame."""
    L, W = float(lf.length), float(lf.half_width)
    eu, ev = np.asarray(lf.e_u, dtype=float), np.asarray(lf.e_v, dtype=float)
    n = np.cross(eu, ev)
    out = []
    for i in range(_SEG):
        s = (i + 0.5) / _SEG
        ends = np.array([(i + 0.25) / _SEG, s, (i + 0.75) / _SEG])
        # the narrowest outline over the segment's middle half: the box stays (nearly) inside
        # the rendered blade, so a planner clear of the seen blade is clear of the box
        w = float(np.min(4.1 * ends * (1 - ends) * (1.25 - ends)))  # fraction of W
        if w <= 0.02:
            continue
        for j in range(_STRIPS):
            t = (-1 + (2 * j + 1) / _STRIPS) * w  # strip centre across the blade, fraction of W
            su, tv = s * L, t * W
            c = lf.origin + su * eu + tv * ev + (lf.curl * tv**2 + lf.droop * su**2) * n
            du = eu + 2 * lf.droop * su * n
            dv = ev + 2 * lf.curl * tv * n
            y = du / np.linalg.norm(du)
            z = dv - (dv @ y) * y
            z /= np.linalg.norm(z)
            R_cam = np.column_stack([np.cross(y, z), y, z])
            half = (_HALF_THICK, L / (2 * _SEG), w * W / _STRIPS)
            out.append(SimLeaf(tuple(_to_base(T, c)), half, T[:3, :3] @ R_cam))
    return out


def scene_objects(
    frame, T_base_camera: np.ndarray, centre_base_m, radius_m: float = 0.2
) -> SceneObjects:
    """Fruits, plant capsules and leaflet boxes of ``frame.scene`` within ``radius_m`` of
    ``centre_base_m`` (3,), in the base frame. ``frame``: a
    :class:`~pickpoint.data.synth.SynthFrame`."""
    T = np.asarray(T_base_camera, dtype=np.float64)
    c0 = np.asarray(centre_base_m, dtype=np.float64)
    scene, out = frame.scene, SceneObjects()

    def near(p, r: float = 0.0) -> bool:
        return float(np.linalg.norm(p - c0)) <= radius_m + r

    def count(kind: int) -> None:
        out.kinds[KIND_NAMES[kind]] = out.kinds.get(KIND_NAMES[kind], 0) + 1

    for f in frame.labels.fruits:
        centre = _to_base(T, f.center_xyz_m)
        if near(centre, f.radius_m):
            rgba = _RIPENESS_RGBA.get(f.ripeness, _RIPENESS_RGBA["green"])
            out.fruits.append(SimFruit(tuple(centre), radius_m=float(f.radius_m), rgba=rgba))
            out.fruit_inst.append(int(f.inst))
            count(FRUIT)
    for cap in scene.capsules:
        kind = scene.instances[cap.inst].kind
        if kind not in OBSTACLE_CAPSULE_KINDS:
            continue
        a, b = _to_base(T, cap.a), _to_base(T, cap.b)
        # distance from c0 to the segment
        ab = b - a
        s = float(np.clip((c0 - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
        if near(a + s * ab, cap.radius) and float(np.linalg.norm(ab)) > 1e-6:
            out.stems.append(SimStem(tuple(a), tuple(b), float(cap.radius)))
            count(kind)
    for lf in scene.leaflets:
        if scene.instances[lf.inst].kind != LEAF:
            continue
        mid = lf.origin + 0.5 * lf.length * np.asarray(lf.e_u)
        if not near(_to_base(T, mid), lf.length):
            continue
        for box in _leaflet_boxes(lf, T):
            if near(np.asarray(box.centre_m), max(box.half_size_m)):
                out.leaves.append(box)
        count(LEAF)
    return out


def depth_points_base(
    depth_mm: np.ndarray, intrinsics, T_base_camera: np.ndarray, flying_mm: float = 8.0
) -> np.ndarray:
    """A depth image (H, W) uint16 mm with its intrinsics as an (N, 3) point cloud in the base
    frame, metres. Pixels without a reading are dropped, and so are *flying pixels* - readings
    that differ by more than ``flying_mm`` from the median of their 5 x 5 neighbourhood, the
    mixed depths a ToF or stereo sensor returns along object edges (the usual filter before
    planning on a depth image; 0 keeps them)."""
    depth = np.asarray(depth_mm)
    keep = depth > 0
    if flying_mm > 0:
        med = cv2.medianBlur(depth.astype(np.uint16), 5).astype(np.int32)
        keep &= np.abs(depth.astype(np.int32) - med) <= flying_mm
    xyz = point_cloud(depth, intrinsics)[keep].astype(np.float64)
    T = np.asarray(T_base_camera, dtype=np.float64)
    return xyz @ T[:3, :3].T + T[:3, 3]
