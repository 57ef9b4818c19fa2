"""Procedural greenhouse scenes: parameters and the scene graph.

A scene is a plain list of primitives (spheres, capsules, leaflets) plus the semantic records that
say which primitives form which bunch. Everything is in the camera optical frame (metres; x right,
y down, z forward), so that the renderer needs no transforms and the labels are exact.

Geometry follows the cherry-tomato setting of seed 000 §2.1: an eye-in-hand RGB-D camera 300-1000
mm from the nearest plant row (seed 000 §2.1.1, Fig. 1); vertical main stems; trusses whose
peduncle leaves the main stem, continues as a rachis with pedicels and 6-20 fruits; compound
leaves occluding fruit and stems (seed 000 Fig. 1b, 1d); a farther row that is rendered but never
labelled (seed 000 §2.1.3, "only cherry tomato bunches on the nearest truss were labeled"). The
picking point sits on the peduncle between the main stem and the first fruit (seed 000 Fig. 3).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError

# Instance kinds (values stored in the ground-truth JSON; never renumber).
BACKGROUND, STEM, PEDUNCLE, RACHIS, PEDICEL, CALYX, FRUIT, LEAF, PETIOLE = range(9)
KIND_NAMES = (
    "background",
    "stem",
    "peduncle",
    "rachis",
    "pedicel",
    "calyx",
    "fruit",
    "leaf",
    "petiole",
)
#: Kinds whose visible pixels make up a bunch's box.
BUNCH_KINDS = (PEDUNCLE, RACHIS, PEDICEL, CALYX, FRUIT)
RIPENESS = ("green", "orange", "red")

# Linear-RGB albedos (before shading and gamma).
_FRUIT_ALBEDO = {
    "red": (0.50, 0.035, 0.02),
    "orange": (0.62, 0.20, 0.02),
    "green": (0.22, 0.38, 0.06),
}
_STEM_ALBEDO = (0.17, 0.30, 0.07)
_LEAF_ALBEDO = (0.06, 0.17, 0.025)


def _range(name: str, value: Any, lo: float = -np.inf, hi: float = np.inf) -> tuple[float, float]:
    try:
        a, b = (_num(name, v) for v in value)
    except (TypeError, ValueError, ConfigError):
        raise ConfigError(
            f"SynthParams.{name}: expected a pair (low, high), got {value!r}"
        ) from None
    if not (np.isfinite(a) and np.isfinite(b) and lo <= a <= b <= hi):
        raise ConfigError(
            f"SynthParams.{name}: expected {lo} <= low <= high <= {hi}, got ({a}, {b})"
        )
    return a, b


def _num(name: str, value: Any) -> float:
    """A real number (not bool, not a string) -> float; else :class:`ConfigError`."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(f"SynthParams.{name}: expected a number, got {value!r}")
    return float(value)


def _prob(name: str, value: Any) -> float:
    v = _num(name, value)
    if not 0.0 <= v <= 1.0:
        raise ConfigError(f"SynthParams.{name}: expected a probability in [0, 1], got {value!r}")
    return v


@dataclass(frozen=True)
class SynthParams:
    """Every knob of the scene generator. Ranges are ``(low, high)`` sampled uniformly per frame.

    Defaults reproduce the setting of seed 000 §2.1 (eye-in-hand camera, nearest row 0.3-1.0 m,
    6-20 fruits per truss of 10-15 mm radius, pickable / non-pickable by peduncle occlusion).
    Load from YAML with ``SynthParams.from_dict(yaml.safe_load(...))``.
    """

    # camera
    width: int = 640
    height: int = 480
    focal_px_per_width: float = 0.96  #: fx = fy = this * width (RealSense-D435-like 69° HFOV)
    # plant rows (camera frame metres)
    row_distance_m: tuple[float, float] = (0.42, 0.78)  #: nearest row's stem plane depth
    far_row_offset_m: tuple[float, float] = (0.55, 1.0)  #: far row behind the nearest row
    stem_spacing_m: tuple[float, float] = (0.16, 0.30)
    stem_radius_m: tuple[float, float] = (0.005, 0.0075)
    trusses_per_stem: tuple[int, int] = (1, 2)
    fruits_per_truss: tuple[int, int] = (6, 20)  #: seed 000 §2.1 cherry tomato trusses
    fruit_radius_m: tuple[float, float] = (0.010, 0.015)
    ripeness_stage: tuple[float, float] = (0.0, 1.0)  #: 0 all green ... 1 all red
    peduncle_length_m: tuple[float, float] = (0.045, 0.075)
    leaves_per_stem: tuple[int, int] = (2, 4)
    leaflets_per_leaf: tuple[int, int] = (3, 7)
    leaflet_length_m: tuple[float, float] = (0.05, 0.10)
    occlusion_rate: float = 0.35  #: probability that a leaf is placed over a truss's peduncle
    # labelling (seed 000 §2.1.3)
    working_distance_m: tuple[float, float] = (0.30, 1.00)
    pick_fraction: float = 0.55  #: picking point position along the peduncle, stem = 0
    pick_neighbourhood_m: float = 0.005  #: half length of peduncle that must be visible
    min_visible_fraction: float = 0.15  #: of the bunch's fruit area, else not labelled
    min_visible_px: int = 80
    # lighting
    ambient: tuple[float, float] = (0.35, 0.7)
    sun: tuple[float, float] = (0.5, 1.3)
    exposure: tuple[float, float] = (0.75, 1.35)
    white_balance: float = 0.12  #: max relative per-channel gain deviation
    motion_blur_prob: float = 0.2
    motion_blur_px: tuple[int, int] = (3, 9)
    color_noise: tuple[float, float] = (1.0, 4.0)  #: sigma in 8-bit levels
    # depth sensor (time-of-flight-like)
    depth_range_m: tuple[float, float] = (0.20, 2.5)  #: outside: 0 = no reading
    depth_sigma_mm: float = 1.0  #: noise sigma at 0 m ...
    depth_sigma_mm_per_m2: float = 3.0  #: ... plus this times z^2
    flying_pixel_prob: float = 0.5  #: per depth-edge pixel
    hole_dark_luma: float = 0.035  #: linear luminance below which depth often drops out
    hole_specular: float = 0.5  #: specular term above which depth often drops out
    hole_prob: float = 0.7

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or not 16 <= int(v) <= 8192:
                raise ConfigError(f"SynthParams.{name}: expected an int in [16, 8192], got {v!r}")
        if not 0.2 <= _num("focal_px_per_width", self.focal_px_per_width) <= 5.0:
            raise ConfigError(
                "SynthParams.focal_px_per_width: expected 0.2..5.0, "
                f"got {self.focal_px_per_width!r}"
            )
        pos = {
            "row_distance_m": (0.05, 10),
            "far_row_offset_m": (0.0, 10),
            "stem_spacing_m": (0.02, 5),
            "stem_radius_m": (0.0005, 0.1),
            "trusses_per_stem": (0, 10),
            "fruits_per_truss": (1, 60),
            "fruit_radius_m": (0.001, 0.1),
            "ripeness_stage": (0.0, 1.0),
            "peduncle_length_m": (0.01, 0.5),
            "leaves_per_stem": (0, 20),
            "leaflets_per_leaf": (1, 15),
            "leaflet_length_m": (0.005, 0.5),
            "working_distance_m": (0.0, 20),
            "ambient": (0.0, 5),
            "sun": (0.0, 5),
            "exposure": (0.01, 10),
            "motion_blur_px": (1, 99),
            "color_noise": (0.0, 100),
            "depth_range_m": (0.0, 50),
        }
        for name, (lo, hi) in pos.items():
            object.__setattr__(self, name, _range(name, getattr(self, name), lo, hi))
        for name in (
            "trusses_per_stem",
            "fruits_per_truss",
            "leaves_per_stem",
            "leaflets_per_leaf",
            "motion_blur_px",
        ):
            a, b = getattr(self, name)
            if a != int(a) or b != int(b):
                raise ConfigError(f"SynthParams.{name}: expected integers, got ({a}, {b})")
            object.__setattr__(self, name, (int(a), int(b)))
        for name in (
            "occlusion_rate",
            "pick_fraction",
            "min_visible_fraction",
            "motion_blur_prob",
            "flying_pixel_prob",
            "hole_prob",
            "white_balance",
        ):
            object.__setattr__(self, name, _prob(name, getattr(self, name)))
        for name in (
            "pick_neighbourhood_m",
            "depth_sigma_mm",
            "depth_sigma_mm_per_m2",
            "hole_dark_luma",
            "hole_specular",
        ):
            v = _num(name, getattr(self, name))
            if not (np.isfinite(v) and v >= 0):
                raise ConfigError(f"SynthParams.{name}: expected a finite value >= 0, got {v!r}")
            object.__setattr__(self, name, v)
        mvp = self.min_visible_px
        if isinstance(mvp, bool) or not isinstance(mvp, int | np.integer) or mvp < 1:
            raise ConfigError(f"SynthParams.min_visible_px: expected an int >= 1, got {mvp!r}")

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` in pixels."""
        return self.width, self.height

    def intrinsics(self) -> Any:
        """Pinhole intrinsics of the synthetic camera (principal point at the image centre)."""
        from pickpoint.rgbd import Intrinsics

        f = float(self.focal_px_per_width) * self.width
        return Intrinsics(
            fx=f,
            fy=f,
            cx=(self.width - 1) / 2.0,
            cy=(self.height - 1) / 2.0,
            width=self.width,
            height=self.height,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (tuples as lists) for YAML/JSON."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    @classmethod
    def from_dict(cls, data: Any, where: str | None = None) -> SynthParams:
        """Inverse of :meth:`to_dict`, validated; ``where`` (e.g. the YAML file) prefixes errors.

        ``data`` must be a mapping of field names; unknown fields, wrong types (``width: abc``,
        a scalar where a ``[low, high]`` pair is expected) and out-of-range values raise a
        one-line :class:`ConfigError` naming the field.
        """
        pre = f"{where}: " if where else ""
        if not isinstance(data, dict):
            raise ConfigError(
                f"{pre}SynthParams: expected a mapping of field: value, got {type(data).__name__}"
            )
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(repr(k) for k in data if k not in known)
        if unknown:
            raise ConfigError(
                f"{pre}SynthParams: unknown field(s) {', '.join(unknown)}; known: {sorted(known)}"
            )
        try:
            return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
        except ConfigError as exc:
            raise ConfigError(f"{pre}{exc}") from None
        except (TypeError, ValueError, OverflowError) as exc:  # defensive: every field is typed
            raise ConfigError(f"{pre}SynthParams: invalid value ({exc})") from None

    def replace(self, **changes: Any) -> SynthParams:
        """Copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------------------------
# scene graph


@dataclass
class Material:
    """Linear-RGB albedo, Blinn-Phong specular strength and exponent, texture kind."""

    albedo: tuple[float, float, float]
    specular: float = 0.0
    shininess: float = 16.0
    texture: int = 0  # 0 none, 1 leaf veins (uses the leaflet's (u, v) coordinates)


@dataclass
class Instance:
    """One entry of the instance buffer's lookup table (id = index in ``Scene.instances``)."""

    kind: int
    material: Material
    row: int = -1
    bunch: int = -1
    fruit: int = -1


@dataclass
class Sphere:
    inst: int
    center: np.ndarray  # (3,)
    radius: float


@dataclass
class Capsule:
    """Cylinder of ``radius`` from ``a`` to ``b`` with hemispherical caps."""

    inst: int
    a: np.ndarray
    b: np.ndarray
    radius: float


@dataclass
class Leaflet:
    """Curved leaf blade: base ``origin``, midrib along ``e_u``, width along ``e_v``.

    Surface: ``origin + s*L*e_u + t*W*e_v + (curl*(t*W)^2 + droop*(s*L)^2) * n`` with ``n = e_u x
    e_v``, for ``|t| <= outline(s)``, ``s`` in [0, 1].
    """

    inst: int
    origin: np.ndarray
    e_u: np.ndarray
    e_v: np.ndarray
    length: float
    half_width: float
    curl: float = 0.0  # 1/m
    droop: float = 0.0  # 1/m
    serration: float = 0.0
    phase: float = 0.0


@dataclass
class FruitRecord:
    inst: int
    center: np.ndarray
    radius: float
    ripeness: str


@dataclass
class Bunch:
    """Semantic record of one truss (bunch): which instances belong to it, and its picking point."""

    index: int
    row: int
    stem: int
    peduncle: np.ndarray  # (N, 3) polyline, stem end first
    pick_point: np.ndarray  # (3,) on the peduncle centreline
    pick_arclength: float
    instance_ids: list[int] = field(default_factory=list)
    peduncle_ids: list[int] = field(default_factory=list)
    fruits: list[FruitRecord] = field(default_factory=list)
    covered_by_construction: bool = False

    def peduncle_samples(self, half_length: float, n: int = 5) -> np.ndarray:
        """``(n, 3)`` centreline points within +-``half_length`` (arc length) of the pick point."""
        return polyline_points(
            self.peduncle, self.pick_arclength + np.linspace(-1, 1, n) * half_length
        )


@dataclass
class Lighting:
    sun_dir: np.ndarray  # unit, pointing from the surface towards the sun (camera frame)
    sun: float
    ambient: float
    wb_gains: np.ndarray  # (3,) RGB
    exposure: float
    blur_px: int = 0  # 0: no motion blur
    blur_angle_deg: float = 0.0
    color_noise: float = 2.0


@dataclass
class Scene:
    """Everything the renderer and the labeller need for one frame."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    instances: list[Instance] = field(default_factory=list)
    spheres: list[Sphere] = field(default_factory=list)
    capsules: list[Capsule] = field(default_factory=list)
    leaflets: list[Leaflet] = field(default_factory=list)
    bunches: list[Bunch] = field(default_factory=list)
    #: large tomatoes of the seed 001 task (:mod:`pickpoint.data.synth.tomato_scene`)
    tomatoes: list[Any] = field(default_factory=list)
    lighting: Lighting | None = None
    background_seed: int = 0
    background_depth_m: float = 3.0
    row_depths_m: list[float] = field(default_factory=list)

    @classmethod
    def empty(cls, params: SynthParams) -> Scene:
        f = float(params.focal_px_per_width) * params.width
        scene = cls(
            params.width, params.height, f, f, (params.width - 1) / 2, (params.height - 1) / 2
        )
        scene.instances.append(Instance(BACKGROUND, Material((0.0, 0.0, 0.0))))
        scene.lighting = Lighting(
            np.array([0.3, -0.8, -0.5]) / np.linalg.norm([0.3, -0.8, -0.5]),
            1.0,
            0.5,
            np.ones(3),
            1.0,
        )
        return scene

    def add_instance(
        self, kind: int, material: Material, row: int = -1, bunch: int = -1, fruit: int = -1
    ) -> int:
        self.instances.append(Instance(kind, material, row, bunch, fruit))
        return len(self.instances) - 1

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """Pinhole projection (N, 3) -> (N, 2); pixel centres at integers, as ``rgbd.project``."""
        xyz = np.atleast_2d(np.asarray(xyz, dtype=np.float64))
        return np.stack(
            [self.fx * xyz[:, 0] / xyz[:, 2] + self.cx, self.fy * xyz[:, 1] / xyz[:, 2] + self.cy],
            axis=1,
        )

    def lookup_tables(self) -> dict[str, np.ndarray]:
        """Per-instance arrays: kind, row, bunch, fruit, albedo (n, 3), specular, shininess.

        Cached until the number of instances changes (instances are only ever appended).
        """
        cached = self.__dict__.get("_lut")
        if cached is not None and cached[0] == len(self.instances):
            return cached[1]
        ins = self.instances
        lut = {
            "kind": np.array([i.kind for i in ins], dtype=np.int32),
            "row": np.array([i.row for i in ins], dtype=np.int32),
            "bunch": np.array([i.bunch for i in ins], dtype=np.int32),
            "fruit": np.array([i.fruit for i in ins], dtype=np.int32),
            "albedo": np.array([i.material.albedo for i in ins], dtype=np.float32).reshape(-1, 3),
            "specular": np.array([i.material.specular for i in ins], dtype=np.float32),
            "shininess": np.array([i.material.shininess for i in ins], dtype=np.float32),
            "texture": np.array([i.material.texture for i in ins], dtype=np.int32),
        }
        self.__dict__["_lut"] = (len(ins), lut)
        return lut


# Small-array helpers: the same arithmetic as np.linalg.norm(x, axis=1) and np.clip(x, 0, 1)
# (so the scene bytes do not change), without their per-call Python overhead (the scene graph
# makes thousands of such calls per frame; docs/benchmarks.md, "Synthetic scenes").


def _norm_rows(x: np.ndarray, keepdims: bool = False) -> np.ndarray:
    """Euclidean norm of each row of ``x`` ``(N, D)`` -> ``(N,)`` (``(N, 1)`` with keepdims)."""
    x = np.asarray(x)
    return np.sqrt(np.add.reduce(x * x, axis=1, keepdims=keepdims))


def _clip01(x: np.ndarray) -> np.ndarray:
    """``np.clip(x, 0, 1)`` for a float array."""
    return np.minimum(np.maximum(x, 0), 1)


def polyline_points(poly: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths ``s`` (clipped to the polyline) along ``poly`` ``(N, 3)``."""
    seg = poly[1:] - poly[:-1]
    seg_len = _norm_rows(seg)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.minimum(np.maximum(np.atleast_1d(np.asarray(s, dtype=np.float64)), 0.0), cum[-1])
    idx = np.minimum(np.maximum(np.searchsorted(cum, s, side="right") - 1, 0), len(seg) - 1)
    t = (s - cum[idx]) / np.maximum(seg_len[idx], 1e-12)
    return poly[idx] + t[:, None] * seg[idx]


# --------------------------------------------------------------------------------------------
# builders (public so that tests can construct scenes by hand)


def _unit(v: np.ndarray) -> np.ndarray:
    x, y, z = np.asarray(v, dtype=np.float64).tolist()
    n = max(math.sqrt(x * x + y * y + z * z), 1e-12)
    return np.array([x / n, y / n, z / n])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross is slow for single vectors)."""
    a0, a1, a2 = np.asarray(a, dtype=np.float64).tolist()
    b0, b1, b2 = np.asarray(b, dtype=np.float64).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


_BEZIER_W: dict[int, np.ndarray] = {}


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays (np.cross has a large per-call overhead)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        shape = np.broadcast_shapes(a.shape, b.shape)
        a, b = np.broadcast_to(a, shape), np.broadcast_to(b, shape)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(a.shape)
    out[..., 0] = a1 * b2 - a2 * b1
    out[..., 1] = a2 * b0 - a0 * b2
    out[..., 2] = a0 * b1 - a1 * b0
    return out


def _bezier(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, n: int) -> np.ndarray:
    """``n`` points of the quadratic Bezier curve p0 -> p2 with control point p1."""
    w = _BEZIER_W.get(n)
    if w is None:
        t = np.linspace(0.0, 1.0, n)
        w = _BEZIER_W[n] = np.stack([(1 - t) ** 2, 2 * (1 - t) * t, t**2], axis=1)
    return w @ np.stack([p0, p1, p2])


def add_tube(scene: Scene, poly: np.ndarray, radius: float, inst: int) -> None:
    """A chain of capsules along polyline ``poly`` ``(N, 3)``, all with instance ``inst``."""
    poly = np.array(poly, dtype=np.float64)  # own copy: the capsules keep row views of it
    r = float(radius)
    scene.capsules.extend(Capsule(inst, poly[i], poly[i + 1], r) for i in range(len(poly) - 1))


def add_stem(
    scene: Scene,
    rng: np.random.Generator,
    x: float,
    z: float,
    radius: float,
    row: int,
    y_top: float = -1.2,
    y_bottom: float = 1.2,
) -> np.ndarray:
    """Vertical main stem with gentle lean and kinks at the nodes; returns its polyline."""
    n = 8
    ys = np.linspace(y_top, y_bottom, n)
    lean = rng.normal(0.0, 0.08)
    xs = x + lean * (ys - ys.mean()) + rng.normal(0.0, 0.006, n)
    zs = z + rng.normal(0.0, 0.008, n)
    poly = np.stack([xs, ys, zs], axis=1)
    g = rng.uniform(0.85, 1.15)
    mat = Material(tuple(_clip01(np.array(_STEM_ALBEDO) * g)), 0.04, 8.0)
    inst = scene.add_instance(STEM, mat, row=row)
    add_tube(scene, poly, radius, inst)
    return poly


def stem_point(poly: np.ndarray, y: float) -> np.ndarray:
    """Point of a (roughly vertical) stem polyline at height ``y``."""
    i = min(max(int(np.searchsorted(poly[:, 1], y)) - 1, 0), len(poly) - 2)
    t = (y - poly[i, 1]) / max(poly[i + 1, 1] - poly[i, 1], 1e-9)
    return poly[i] + t * (poly[i + 1] - poly[i])


def add_truss(
    scene: Scene,
    rng: np.random.Generator,
    params: SynthParams,
    attach: np.ndarray,
    row: int,
    stem: int,
    out_dir: np.ndarray | None = None,
    n_fruits: int | None = None,
    stage: float | None = None,
    detail: bool = True,
) -> Bunch:
    """A truss: peduncle from ``attach`` (on the stem), rachis, pedicels, calyces and fruits.

    ``out_dir`` is the horizontal direction the peduncle grows in (default: towards the camera with
    a random sideways component). Returns the :class:`Bunch` record (also appended to the scene).
    """
    b_index = len(scene.bunches)
    if out_dir is None:
        ang = rng.uniform(-1.1, 1.1)
        out_dir = np.array([np.sin(ang), 0.0, -np.cos(ang)])
    out_dir = _unit(np.asarray(out_dir, dtype=np.float64))
    if n_fruits is None:
        n_fruits = int(rng.integers(params.fruits_per_truss[0], params.fruits_per_truss[1] + 1))
    if stage is None:
        stage = rng.uniform(*params.ripeness_stage)
    radius = rng.uniform(*params.fruit_radius_m)
    down = np.array([0.0, 1.0, 0.0])
    length = rng.uniform(*params.peduncle_length_m)
    # peduncle: out and slightly up, then arching down (seed 000 Fig. 3)
    p0 = np.asarray(attach, dtype=np.float64)
    p1 = p0 + out_dir * length * 0.65 - down * length * 0.25
    p2 = p0 + out_dir * length + down * length * 0.25
    ped = _bezier(p0, p1, p2, 5)
    stem_mat = Material(tuple(_clip01(np.array(_STEM_ALBEDO) * rng.uniform(0.9, 1.25))), 0.05, 10.0)
    bunch = Bunch(b_index, row, stem, ped, np.zeros(3), 0.0)
    seg_len = _norm_rows(np.diff(ped, axis=0))
    bunch.pick_arclength = float(params.pick_fraction * seg_len.sum())
    bunch.pick_point = polyline_points(ped, bunch.pick_arclength)[0]
    inst = scene.add_instance(PEDUNCLE, stem_mat, row=row, bunch=b_index)
    add_tube(scene, ped, rng.uniform(0.0022, 0.003), inst)
    bunch.peduncle_ids.append(inst)
    bunch.instance_ids.append(inst)
    # rachis: hangs down from the peduncle's end, zig-zag of fruits along it
    rachis_len = max(0.05, n_fruits * radius * 1.05)
    side = _unit(_cross(down, out_dir))
    r0 = ped[-1]
    r2 = (
        r0
        + down * rachis_len
        + out_dir * rachis_len * rng.uniform(0.0, 0.35)
        + side * rng.normal(0.0, 0.15) * rachis_len
    )
    r1 = (r0 + r2) / 2 + out_dir * rachis_len * rng.uniform(0.05, 0.2)
    rachis = _bezier(r0, r1, r2, 4)
    inst_r = scene.add_instance(RACHIS, stem_mat, row=row, bunch=b_index)
    add_tube(scene, rachis, 0.0022, inst_r)
    bunch.instance_ids.append(inst_r)
    inst_p = scene.add_instance(PEDICEL, stem_mat, row=row, bunch=b_index)
    bunch.instance_ids.append(inst_p)
    calyx_mat = Material((0.09, 0.22, 0.035), 0.02, 8.0)
    inst_c = scene.add_instance(CALYX, calyx_mat, row=row, bunch=b_index)
    bunch.instance_ids.append(inst_c)
    total = float(_norm_rows(np.diff(rachis, axis=0)).sum())
    k = np.arange(n_fruits)
    s = total * (0.08 + 0.92 * (k + 0.5) / n_fruits)
    base = polyline_points(rachis, s)
    az = (k % 2) * np.pi + rng.normal(0.0, 0.6, n_fruits) + np.pi / 2
    d = (
        np.cos(az)[:, None] * side
        + np.sin(az)[:, None] * out_dir * 0.9
        + rng.uniform(0.1, 0.6, n_fruits)[:, None] * down
    )
    d /= _norm_rows(d, keepdims=True)
    ped_len = rng.uniform(0.008, 0.014, n_fruits)
    r = radius * rng.uniform(0.9, 1.1, n_fruits)
    tip = base + d * ped_len[:, None]
    center = tip + d * (r * 0.9)[:, None] + down * (r * 0.25)[:, None]
    # ripening proceeds from the proximal end of the truss (older fruit ripen first)
    score = stage + 0.45 * (1.0 - k / max(n_fruits - 1, 1)) - 0.2 + rng.normal(0.0, 0.08, n_fruits)
    jitter = rng.uniform(0.85, 1.15, (n_fruits, 3))
    shin = rng.uniform(30, 70, n_fruits)
    ripe = np.where(score > 0.66, 2, np.where(score > 0.4, 1, 0))
    table = np.array([_FRUIT_ALBEDO[n] for n in RIPENESS])
    albs = _clip01(table[ripe] * jitter).tolist()
    calyx = tip + d * (r * 0.25)[:, None]
    rl, shl = r.tolist(), shin.tolist()
    for i in range(n_fruits):
        if detail:
            scene.capsules.append(Capsule(inst_p, base[i], tip[i], 0.0012))
            scene.spheres.append(Sphere(inst_c, calyx[i], rl[i] * 0.32))
        ripeness = RIPENESS[ripe[i]]
        fmat = Material(tuple(albs[i]), 0.55, shl[i])
        inst_f = scene.add_instance(FRUIT, fmat, row=row, bunch=b_index, fruit=i)
        scene.spheres.append(Sphere(inst_f, center[i], rl[i]))
        bunch.fruits.append(FruitRecord(inst_f, center[i], rl[i], ripeness))
        bunch.instance_ids.append(inst_f)
    scene.bunches.append(bunch)
    return bunch


def add_leaflet(
    scene: Scene,
    rng: np.random.Generator,
    origin: np.ndarray,
    e_u: np.ndarray,
    normal_hint: np.ndarray,
    length: float,
    inst: int,
) -> Leaflet:
    """One leaflet at ``origin`` pointing along ``e_u``, its blade facing ``normal_hint``."""
    e_u = _unit(e_u)
    e_v = _unit(_cross(normal_hint, e_u))
    if not np.isfinite(e_v).all() or np.linalg.norm(e_v) < 0.5:
        e_v = _unit(_cross([0.0, 0.0, -1.0], e_u))
    leaf = Leaflet(
        inst,
        np.asarray(origin, dtype=np.float64),
        e_u,
        e_v,
        float(length),
        float(length * rng.uniform(0.22, 0.32)),
        curl=float(rng.uniform(-12, 12)),
        droop=float(rng.uniform(-3, 3)),
        serration=float(rng.uniform(0.03, 0.1)),
        phase=float(rng.uniform(0, 2 * np.pi)),
    )
    scene.leaflets.append(leaf)
    return leaf


def _leaf_material(rng: np.random.Generator) -> Material:
    alb = np.array(_LEAF_ALBEDO) * rng.uniform(0.75, 1.3) * rng.uniform(0.9, 1.1, 3)
    return Material(tuple(_clip01(alb)), float(rng.uniform(0.05, 0.15)), 12.0, texture=1)


def add_leaf(
    scene: Scene, rng: np.random.Generator, params: SynthParams, attach: np.ndarray, row: int
) -> None:
    """Compound tomato leaf: petiole from the stem with pairs of leaflets and a terminal one."""
    ang = rng.uniform(0, 2 * np.pi)
    out = _unit(np.array([np.cos(ang), rng.uniform(-0.5, 0.4), np.sin(ang) - 0.5]))
    length = rng.uniform(0.12, 0.3)
    p0 = np.asarray(attach, dtype=np.float64)
    p2 = p0 + out * length + np.array([0.0, rng.uniform(0.0, 0.12), 0.0])
    p1 = (p0 + p2) / 2 - np.array([0.0, 0.04, 0.0])
    poly = _bezier(p0, p1, p2, 4)
    mat = _leaf_material(rng)
    pet = scene.add_instance(PETIOLE, Material(_STEM_ALBEDO, 0.03, 8.0), row=row)
    add_tube(scene, poly, 0.0022, pet)
    inst = scene.add_instance(LEAF, mat, row=row)
    n_leaflets = int(rng.integers(params.leaflets_per_leaf[0], params.leaflets_per_leaf[1] + 1))
    face = _unit(np.array([rng.normal(0, 0.4), rng.uniform(-1.0, -0.2), rng.uniform(-1.0, -0.3)]))
    seg = np.diff(poly, axis=0)
    total = float(_norm_rows(seg).sum())
    k = np.arange(n_leaflets)
    s = np.where(
        k == n_leaflets - 1, total, total * (0.35 + 0.6 * (k // 2) / max(n_leaflets // 2, 1))
    )
    bases = polyline_points(poly, s)
    seg_i = np.minimum((s / total * (len(seg) - 0.01)).astype(int), len(seg) - 1)
    axes = seg[seg_i] / _norm_rows(seg[seg_i], keepdims=True)
    jit = rng.normal(0, 0.15, (n_leaflets, 3))
    mix = rng.uniform(0.3, 0.9, n_leaflets)
    faces = face + rng.normal(0, 0.25, (n_leaflets, 3))
    lengths = rng.uniform(*params.leaflet_length_m, n_leaflets)
    widths = lengths * rng.uniform(0.22, 0.32, n_leaflets)
    curl = rng.uniform(-12, 12, n_leaflets)
    droop = rng.uniform(-3, 3, n_leaflets)
    serr = rng.uniform(0.03, 0.1, n_leaflets)
    phase = rng.uniform(0, 2 * np.pi, n_leaflets)
    # leaflet directions, vectorised: pairs point sideways (alternating) and forwards
    sgn = np.where(k % 2 == 0, 1.0, -1.0)[:, None]
    sideways = _cross_rows(face, axes)
    sideways /= np.maximum(_norm_rows(sideways, keepdims=True), 1e-12)
    d = np.where((k == n_leaflets - 1)[:, None], axes, sgn * sideways + axes * mix[:, None])
    d /= np.maximum(_norm_rows(d, keepdims=True), 1e-12)
    e_u = d + jit
    e_u /= np.maximum(_norm_rows(e_u, keepdims=True), 1e-12)
    e_v = _cross_rows(faces, e_u)
    nv = _norm_rows(e_v, keepdims=True)
    fallback = _cross_rows(np.array([0.0, 0.0, -1.0]), e_u)
    e_v = np.where(nv > 1e-6, e_v / np.maximum(nv, 1e-12), fallback)
    e_v /= np.maximum(_norm_rows(e_v, keepdims=True), 1e-12)
    for i in range(n_leaflets):
        scene.leaflets.append(
            Leaflet(inst, bases[i], e_u[i], e_v[i], float(lengths[i]), float(widths[i]),
                    curl=float(curl[i]), droop=float(droop[i]), serration=float(serr[i]),
                    phase=float(phase[i]))
        )  # fmt: skip


def add_covering_leaf(
    scene: Scene,
    rng: np.random.Generator,
    point: np.ndarray,
    gap_m: float = 0.03,
    length: float = 0.085,
) -> Leaflet:
    """A leaflet between the camera and ``point`` whose blade centre sits on the viewing ray.

    Used to make a bunch non-pickable *by construction* (its picking point is hidden).
    """
    point = np.asarray(point, dtype=np.float64)
    ray = _unit(point)
    centre = point - ray * gap_m
    ang = rng.uniform(0, 2 * np.pi)
    e_u = _unit(_cross(ray, [np.cos(ang), np.sin(ang), 0.0]))
    origin = centre - e_u * length * 0.5
    inst = scene.add_instance(LEAF, _leaf_material(rng))
    leaf = Leaflet(
        inst,
        origin,
        e_u,
        _unit(_cross(-ray, e_u)),
        float(length),
        float(length * 0.3),
        curl=float(rng.uniform(-6, 6)),
        droop=0.0,
        serration=0.05,
        phase=float(rng.uniform(0, 6.28)),
    )
    scene.leaflets.append(leaf)
    return leaf


def plant_rows(scene: Scene, params: SynthParams, rng: np.random.Generator) -> tuple[float, float]:
    """Draw the depths of the nearest and the far plant row and the background behind them
    (recorded on ``scene``); returns ``(z_near, z_far)`` in metres."""
    z_near = rng.uniform(*params.row_distance_m)
    z_far = z_near + rng.uniform(*params.far_row_offset_m)
    scene.row_depths_m = [float(z_near), float(z_far)]
    scene.background_depth_m = float(z_far + rng.uniform(1.0, 3.0))
    scene.background_seed = int(rng.integers(0, 2**31 - 1))
    return float(z_near), float(z_far)


def stem_positions(
    scene: Scene, params: SynthParams, rng: np.random.Generator, z_row: float
) -> tuple[float, list[float]]:
    """Stem x positions (metres) of a row at depth ``z_row`` covering the view, spaced by
    ``params.stem_spacing_m``; returns ``(half view height at z_row, xs)``."""
    half_w = z_row * params.width / 2 / scene.fx
    half_h = z_row * params.height / 2 / scene.fy
    spacing = rng.uniform(*params.stem_spacing_m)
    x = -half_w - rng.uniform(0.0, spacing)
    xs = []
    while x < half_w + 0.1:
        xs.append(x)
        x += spacing * rng.uniform(0.8, 1.2)
    return half_h, xs


def sample_lighting(params: SynthParams, rng: np.random.Generator) -> Lighting:
    """Sun direction and strength, ambient, white balance, exposure, motion blur and colour
    noise of one frame, drawn from ``params``' ranges."""
    az = rng.uniform(-np.pi, np.pi)
    sun_dir = _unit(np.array([np.cos(az) * 0.6, -rng.uniform(0.4, 1.0), -rng.uniform(0.1, 0.9)]))
    wb = 1.0 + rng.uniform(-params.white_balance, params.white_balance, 3)
    blur = 0
    if rng.random() < params.motion_blur_prob:
        blur = int(rng.integers(params.motion_blur_px[0], params.motion_blur_px[1] + 1))
    return Lighting(
        sun_dir=sun_dir,
        sun=float(rng.uniform(*params.sun)),
        ambient=float(rng.uniform(*params.ambient)),
        wb_gains=wb / wb.mean(),
        exposure=float(rng.uniform(*params.exposure)),
        blur_px=blur,
        blur_angle_deg=float(rng.uniform(0, 180)),
        color_noise=float(rng.uniform(*params.color_noise)),
    )


def generate_scene(params: SynthParams, rng: np.random.Generator) -> Scene:
    """Draw one random greenhouse scene (nearest row, far row, background, lighting)."""
    scene = Scene.empty(params)
    for row, z_row in enumerate(plant_rows(scene, params, rng)):
        half_h, xs = stem_positions(scene, params, rng, z_row)
        for si, xs_i in enumerate(xs):
            z_stem = z_row + rng.normal(0.0, 0.04)
            poly = add_stem(scene, rng, xs_i, z_stem, rng.uniform(*params.stem_radius_m), row)
            n_tr = int(rng.integers(params.trusses_per_stem[0], params.trusses_per_stem[1] + 1))
            for t in range(n_tr):
                y_att = rng.uniform(-half_h * 1.1, half_h * 0.3) + t * 0.12
                attach = stem_point(poly, y_att)
                # offset the attachment to the stem surface towards the camera
                attach = attach + np.array([0.0, 0.0, -0.004])
                bunch = add_truss(scene, rng, params, attach, row, si, detail=row == 0)
                if row == 0 and rng.random() < params.occlusion_rate:
                    add_covering_leaf(
                        scene,
                        rng,
                        bunch.pick_point,
                        gap_m=rng.uniform(0.015, 0.06),
                        length=rng.uniform(0.06, 0.1),
                    )
                    bunch.covered_by_construction = True
            n_lv = int(rng.integers(params.leaves_per_stem[0], params.leaves_per_stem[1] + 1))
            if row > 0:  # far row: fewer, cheaper leaves (they are small on screen)
                n_lv = (n_lv + 1) // 2
            for _ in range(n_lv):
                attach = stem_point(poly, rng.uniform(-half_h * 1.3, half_h * 1.3))
                add_leaf(scene, rng, params, attach, row)
    # lighting and camera effects
    scene.lighting = sample_lighting(params, rng)
    return scene
