"""Synthetic forward-sensor frames of a greenhouse aisle with exact obstacle truth.

The test bench of seed 002 §2.2.1 ("obstacle avoidance testing was carried out by dropping
objects on the ground in front of the AGV"), rendered: a concrete floor with the two embedded
steel rails the AGV runs on (seed 002 §2.1.1: "embedded tracks on the ground"), plant rows
(leafy canopy walls) on both sides beyond the corridor, light variation (gain, direction, canopy
shadow stripes, vignetting), and on the floor: dropped objects (balls, boxes, standing and lying
cylinders), fallen vine strands, people-sized boxes (0.3 x 0.5 x 1.7 m), flat marks and
shadows. Depth is ray-cast analytically (``_raycast``) and passed through a ToF model
(``_aisle_render.ToFNoise``: sigma ~ 1% of range, dropouts, flying pixels at depth edges).

Truth (:class:`ObjectTruth`), per object: ``diameter_m`` = its maximum horizontal extent, the
diameter of its footprint (ball/standing cylinder: diameter; box and lying cylinder: footprint
diagonal; vine: largest distance between two of its points; person: 0.58 m); ``distance_m`` =
forward (x) distance from the sensor of its nearest point inside the corridor (where the AGV
would meet it; of the whole object when it is outside); ``in_corridor`` = any part within the
corridor half-width (``corridor_overlap_m``: how far it reaches in, < 0: by how much it misses);
``occluded`` = fewer than half of its pixels visible, and ``expected_zone`` from
:meth:`ObstacleConfig.zone_of` ("none" below ``min_diameter_m``, outside the corridor or beyond
``max_range_m``). Random dropped objects are drawn either with a max horizontal extent (and
height) *below* 1.6 cm (pebbles) or *at least* 2 cm in every horizontal width and in height;
the 1.6-2 cm band, where a sensor with ~2-4 mm
pixels cannot tell which side of 2 cm an object is, is not drawn (docs/obstacles.md). Vines are
1.2-2 cm thick and 0.3-0.9 m long: obstacles by their extent.

Randomness only through the ``numpy.random.Generator`` passed in: same seed, same bytes.
"""

from __future__ import annotations

import colorsys
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from pickpoint.rgbd.camera import Intrinsics
from pickpoint.robot.obstacles._aisle_objects import (
    AisleObject,
    FloorPatch,
    box_object,
    cylinder_object,
    person_object,
    random_drop,
    random_vine,
    rgb_tuple,
    sphere_object,
    vine_object,
)
from pickpoint.robot.obstacles._aisle_render import (
    TEXTURE_SEEDS,
    ToFNoise,
    cast_and_shade,
    tof_depth,
)
from pickpoint.robot.obstacles._raycast import nearest_x_in_band
from pickpoint.robot.obstacles.config import ObstacleConfig, SensorMount, tof30_intrinsics

__all__ = ["AisleObject", "AisleScene", "AisleTruth", "FloorPatch", "ObjectTruth", "ToFNoise",
           "aisle_sequence", "box_object", "cylinder_object", "person_object", "render_aisle",
           "render_scene", "sphere_object", "vine_object"]  # fmt: skip

OCCLUDED_BELOW = 0.5  #: visible fraction under which an object counts as occluded


@dataclass(frozen=True)
class AisleScene:
    """The aisle: objects and floor patches in the world frame, floor/rail colours, the plant
    rows' canopy faces at ``|y| = row_half_width_m``, lighting and the texture seed."""

    objects: tuple[AisleObject, ...] = ()
    patches: tuple[FloorPatch, ...] = ()
    floor_rgb: tuple[int, int, int] = (150, 146, 138)
    rail_rgb: tuple[int, int, int] = (168, 170, 175)
    rail_gauge_m: float = 0.55
    rail_width_m: float = 0.06
    row_half_width_m: float = 0.75
    light_gain: float = 1.0
    light_dir: tuple[float, float, float] = (0.3, 0.2, 1.0)
    canopy_shadow: float = 0.0
    texture_seed: int = 0

    @classmethod
    def random(
        cls,
        rng: np.random.Generator,
        intrinsics: Intrinsics | None = None,
        mount: SensorMount | None = None,
        n_objects: int = 4,
        x_range: tuple[float, float] = (0.4, 3.4),
        vine_prob: float = 0.35,
        person_prob: float = 0.15,
        small_prob: float = 0.35,
        max_patches: int = 2,
    ) -> AisleScene:
        """Draw an aisle: ``n_objects`` dropped objects with their nearest point at
        ``x_range`` ahead (m) and lateral offset up to 0.65 m (corridor 0.4 m + beyond), a vine
        and a person (0.5-3 m ahead) with the given probabilities, and up to ``max_patches``
        marks and shadows. Objects are placed where the sensor sees their whole footprint,
        without overlaps (40 tries each; an object that finds no place is left out)."""
        intr = intrinsics or tof30_intrinsics()
        mount = mount or SensorMount()
        g = float(rng.uniform(115, 175))
        floor_rgb = rgb_tuple(np.array([g * rng.uniform(1.0, 1.06), g, g * rng.uniform(0.88, 1.0)]))
        placed: list[AisleObject] = []
        wanted = ["drop"] * n_objects
        if rng.random() < vine_prob:
            wanted.append("vine")
        if rng.random() < person_prob:
            wanted.append("person")
        for what in wanted:
            for _try in range(40):
                x0 = float(rng.uniform(*x_range))
                y0 = float(rng.uniform(-0.65, 0.65))
                if what == "drop":
                    obj = random_drop(rng, x0, y0, floor_rgb, rng.random() < small_prob)
                elif what == "vine":
                    obj = random_vine(rng, x0, y0)
                else:
                    yaw = float(rng.uniform(-0.4, 0.4))
                    obj = person_object(min(max(x0, 0.5), 3.0), float(rng.uniform(-0.5, 0.5)), yaw,
                                        rgb_tuple(rng.uniform(20, 230, 3)))  # fmt: skip
                if _footprint_in_view(obj, intr, mount) and not _overlaps(obj, placed):
                    placed.append(obj)
                    break
        patches = []
        for _ in range(int(rng.integers(0, max_patches + 1))):
            hsv = (rng.random(), rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0))
            vivid = rgb_tuple(255 * np.array(colorsys.hsv_to_rgb(*hsv)))
            patches.append(FloorPatch("mark", (rng.uniform(0.4, 3.4), rng.uniform(-0.6, 0.6)),
                                      (rng.uniform(0.02, 0.3), rng.uniform(0.02, 0.15)),
                                      rng.uniform(0, np.pi), vivid))  # fmt: skip
        for _ in range(int(rng.integers(0, max_patches + 1))):
            centre = (rng.uniform(0.4, 3.4), rng.uniform(-0.6, 0.6))
            axes = (rng.uniform(0.1, 0.5), rng.uniform(0.05, 0.3))
            gain = rng.uniform(0.35, 0.7)
            patches.append(FloorPatch("shadow", centre, axes, rng.uniform(0, np.pi), gain=gain))
        light = (float(rng.uniform(-0.6, 0.6)), float(rng.uniform(-0.6, 0.6)), 1.0)
        shadow = float(rng.uniform(0.0, 0.5)) if rng.random() < 0.5 else 0.0
        return cls(tuple(placed), tuple(patches), floor_rgb=floor_rgb,
                   light_gain=float(rng.uniform(0.6, 1.3)), light_dir=light, canopy_shadow=shadow,
                   texture_seed=int(rng.integers(0, TEXTURE_SEEDS)))  # fmt: skip


@dataclass(frozen=True)
class ObjectTruth:
    """Exact truth of one object in one frame (see the module docstring); metres."""

    index: int
    kind: str
    diameter_m: float
    height_m: float
    distance_m: float
    lateral_m: float
    y_min_m: float
    y_max_m: float
    in_corridor: bool
    corridor_overlap_m: float
    pixels: int
    visible_fraction: float
    occluded: bool
    expected_zone: str


@dataclass(frozen=True)
class AisleTruth:
    """Truth of a frame: ``objects``, ``labels`` (H, W) int16 (object index where at least half
    of a pixel's sub-rays hit it, else -1), marks/shadows drawn, the AGV's position."""

    objects: tuple[ObjectTruth, ...]
    labels: np.ndarray = field(repr=False)
    n_marks: int = 0
    n_shadows: int = 0
    agv_x: float = 0.0

    @property
    def command(self) -> str:
        """Truth command: the most severe expected zone among the objects not occluded
        (red -> "stop", yellow -> "slow", otherwise "go")."""
        zones = {o.expected_zone for o in self.objects if not o.occluded}
        return "stop" if "red" in zones else "slow" if "yellow" in zones else "go"


# ---- object builders (distance = x of the nearest point, lateral = y of the centre) ----------
def _footprint_in_view(obj: AisleObject, intr: Intrinsics, mount: SensorMount) -> bool:
    lo, hi = obj.bounds()
    corners = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    cam = (corners - [0.0, 0.0, mount.height_m]) @ mount.R_agv_camera
    if np.any(cam[:, 2] <= 0.05):
        return False
    u = intr.fx * cam[:, 0] / cam[:, 2] + intr.cx
    v = intr.fy * cam[:, 1] / cam[:, 2] + intr.cy
    m = 3.0
    return bool(
        np.all((u >= m) & (u <= intr.width - 1 - m) & (v >= m) & (v <= intr.height - 1 - m))
    )


def _overlaps(obj: AisleObject, others: list[AisleObject], gap: float = 0.03) -> bool:
    lo, hi = obj.bounds()
    for other in others:
        olo, ohi = other.bounds()
        if np.all(lo[:2] - gap < ohi[:2]) and np.all(olo[:2] - gap < hi[:2]):
            return True
    return False


def _camera_pose(mount: SensorMount, agv_x: float, rng, wobble: bool):
    if wobble:  # the AGV rocking on its rails: pitch/roll sigma 0.25 deg, height sigma 5 mm
        mount = SensorMount(mount.height_m + float(rng.normal(0, 0.005)),
                            mount.pitch_deg + float(rng.normal(0, 0.25)),
                            mount.roll_deg + float(rng.normal(0, 0.25)))  # fmt: skip
    return mount.R_agv_camera, np.array([agv_x, 0.0, mount.height_m])


def render_scene(
    scene: AisleScene,
    rng: np.random.Generator,
    intrinsics: Intrinsics | None = None,
    mount: SensorMount | None = None,
    agv_x: float = 0.0,
    noise: ToFNoise | None = None,
    wobble: bool = True,
    config: ObstacleConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, AisleTruth]:
    """Render one forward frame of ``scene`` with the AGV's sensor foot at ``agv_x`` (m).

    Returns:
        ``color`` (H, W, 3) uint8 RGB, ``depth_mm`` (H, W) uint16 (0 = no reading) registered to
        it, and the :class:`AisleTruth` (zones from ``config``, default :class:`ObstacleConfig`).
    """
    intr = intrinsics or tof30_intrinsics()
    mount = mount or SensorMount()
    cfg = config or ObstacleConfig()
    R, o = _camera_pose(mount, agv_x, rng, wobble)
    cast = cast_and_shade(scene, intr, R, o)
    color, depth = tof_depth(cast, noise or ToFNoise(), rng)
    hits = cast["hits"]
    labels = np.full((intr.height, intr.width), -1, np.int16)
    objs = []
    hw = cfg.corridor_half_width_m
    for k, obj in enumerate(scene.objects):
        labels[hits[..., k] >= 2] = k
        visible = int(hits[..., k].sum(dtype=np.int64))
        frac = visible / cast["alone"][k] if cast["alone"][k] else 0.0
        lo, hi = obj.bounds()
        in_corr = bool(hi[1] >= -hw and lo[1] <= hw)
        near = min(nearest_x_in_band(p, hw) for p in obj.parts) if in_corr else lo[0]
        dist = float(min(near, hi[0]) - agv_x)
        zone = "none"
        if obj.diameter_m >= cfg.min_diameter_m and in_corr:
            zone = cfg.zone_of(dist)
        objs.append((k, obj, dist, in_corr, frac, zone, lo, hi))
    truth = tuple(
        ObjectTruth(
            index=k,
            kind=obj.kind,
            diameter_m=float(obj.diameter_m),
            height_m=float(hi[2]),
            distance_m=dist,
            lateral_m=float(0.5 * (lo[1] + hi[1])),
            y_min_m=float(lo[1]),
            y_max_m=float(hi[1]),
            in_corridor=in_corr,
            corridor_overlap_m=float(min(hi[1], hw) - max(lo[1], -hw)),
            pixels=int((labels == k).sum()),
            visible_fraction=float(frac),
            occluded=bool(frac < OCCLUDED_BELOW),
            expected_zone=zone,
        )
        for k, obj, dist, in_corr, frac, zone, lo, hi in objs
    )
    n_marks = sum(p.kind == "mark" for p in scene.patches)
    return color, depth, AisleTruth(truth, labels, n_marks, len(scene.patches) - n_marks, agv_x)


def render_aisle(
    rng: np.random.Generator,
    intrinsics: Intrinsics | None = None,
    mount: SensorMount | None = None,
    n_objects: int = 4,
    noise: ToFNoise | None = None,
    config: ObstacleConfig | None = None,
    **scene_kw,
) -> tuple[np.ndarray, np.ndarray, AisleTruth]:
    """Draw a random aisle (:meth:`AisleScene.random`) and render it (:func:`render_scene`).

    Example:
        >>> color, depth, truth = render_aisle(np.random.default_rng(0))
        >>> color.shape, depth.dtype.name, len(truth.objects) >= 1
        ((480, 640, 3), 'uint16', True)
    """
    scene = AisleScene.random(rng, intrinsics, mount, n_objects, **scene_kw)
    return render_scene(scene, rng, intrinsics, mount, noise=noise, config=config)


def aisle_sequence(
    rng: np.random.Generator,
    n_frames: int,
    speed_m_s: float = 0.5,
    fps: float = 10.0,
    intrinsics: Intrinsics | None = None,
    mount: SensorMount | None = None,
    n_objects: int = 3,
    scene: AisleScene | None = None,
    noise: ToFNoise | None = None,
    config: ObstacleConfig | None = None,
) -> Iterator[tuple[np.ndarray, np.ndarray, AisleTruth]]:
    """Frames of the AGV driving forward at ``speed_m_s`` through one static aisle (objects
    drawn 2.2-4.0 m ahead unless ``scene`` is given), ``fps`` frames per second: each frame the
    objects come ``speed_m_s / fps`` metres closer. Yields ``(color, depth_mm, truth)``."""
    scene = scene or AisleScene.random(rng, intrinsics, mount, n_objects, x_range=(2.2, 4.0))
    for i in range(n_frames):
        yield render_scene(scene, rng, intrinsics, mount, i * speed_m_s / fps, noise,
                           config=config)  # fmt: skip
