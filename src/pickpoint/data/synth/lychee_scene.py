"""Lychee orchard scenes for the seed 003 task (YOLO-SCM: detection, clustering, branches).

Seed 003 §1 photographs dispersed lychee clusters in a natural orchard with an RGB-D camera and
cuts each cluster on its fruit-bearing branch; §3.1 tests under three light conditions (low,
strong, shadow) and two occlusion kinds (by fruit, by branches and leaves); §3.4 places the
cutting point where the cluster's branches meet (Fig. 25a: "the horizontal distance between the
inner intersection points reaches 0"). This module builds such scenes from the primitives and
the renderer of :mod:`pickpoint.data.synth.scene` (camera frame, metres, y down):

* one or two thick woody **main branches** (radius ``SynthParams.stem_radius_m``) cross the
  upper part of the view, roughly horizontal or diagonal, leaving the frame;
* per cluster a thin **fruit-bearing branch** (radius 1.5-3 mm) hangs 5-15 cm
  (``peduncle_length_m``) from a main branch down to its **fork**, where 2-4 **sub-branches**
  (the panicle) spread downwards and carry 3-15 fruits (``fruits_per_truss``) of radius 14-20 mm
  (``fruit_radius_m``) on short **pedicels**;
* the fork is the cluster's true **cutting point** (one cut there removes the whole cluster);
  every fruit's silhouette lies below it (in 3D its top is >= :data:`FORK_CLEARANCE_M` below the
  fork, and in the image the top of its disc is >= :data:`FORK_CLEARANCE_PX` below the fork's
  pixel);
* glossy elliptic lychee leaflets on twigs of the main branches, leaves between the camera and
  some clusters (``occlusion_rate``), a background canopy with far clusters (never labelled);
* one light condition per frame, drawn with :data:`LIGHT_SHARES` (seed 003 §3.1, Tables 2-3).

Instance kinds reuse :mod:`~pickpoint.data.synth.scene`'s numbering (:data:`KIND_ROLES`): main
branch = ``STEM``, fruit-bearing branch = ``PEDUNCLE``, sub-branch = ``RACHIS``, pedicel =
``PEDICEL``, leaf twig = ``PETIOLE``; the woody ones are :data:`WOODY_KINDS`. Each cluster is
also a :class:`~pickpoint.data.synth.scene.Bunch` (its picking point = the fork) so that the
shared labeller and ground truth work unchanged. See docs/data.md, "Lychee scenes (seed 003)".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pickpoint.data.synth.scene import (
    FRUIT,
    LEAF,
    PEDICEL,
    PEDUNCLE,
    PETIOLE,
    RACHIS,
    STEM,
    Bunch,
    Capsule,
    FruitRecord,
    Leaflet,
    Material,
    Scene,
    Sphere,
    SynthParams,
    _bezier,
    _cross,
    _unit,
    add_tube,
    plant_rows,
    polyline_points,
    sample_lighting,
)

__all__ = ["FORK_CLEARANCE_M", "FORK_CLEARANCE_PX", "KIND_ROLES", "LIGHT_SHARES", "LYCHEE_PARAMS",
           "WOODY_KINDS", "LycheeCluster", "LycheeFruit", "LycheeScene",
           "generate_lychee_scene"]  # fmt: skip

#: Kinds whose pixels are "branch" in the segmentation masks (all woody parts).
WOODY_KINDS = (STEM, PEDUNCLE, RACHIS, PEDICEL)
#: What each reused instance kind means in a lychee scene.
KIND_ROLES = {STEM: "main branch", PEDUNCLE: "fruit-bearing branch", RACHIS: "sub-branch",
              PEDICEL: "pedicel", PETIOLE: "leaf twig", LEAF: "leaflet",
              FRUIT: "fruit"}  # fmt: skip
#: Share of frames per light condition. Seed 003 §3.1 tests 122 low / 235 strong / 164 shadow
#: images (0.23 / 0.45 / 0.31); pickpoint keeps some "normal" frames too (docs/data.md).
LIGHT_SHARES = {"low": 0.25, "strong": 0.35, "shadow": 0.25, "normal": 0.15}
#: Smallest 3D height of the fork above the top of any fruit of its cluster (metres).
FORK_CLEARANCE_M = 0.01
#: Smallest image distance from the fork's pixel down to the top of any fruit's disc (pixels).
FORK_CLEARANCE_PX = 3.0

#: :class:`SynthParams` defaults adapted to seed 003's orchard (what ``pickpoint synth --task
#: lychee`` applies under the values of a ``--params`` file). Meanings in this task:
#: ``row_distance_m`` depth of the clusters' plane (fruit 18-50 px across at 640x480);
#: ``far_row_offset_m`` background canopy behind it; ``trusses_per_stem`` clusters per frame;
#: ``stem_spacing_m`` horizontal spacing of neighbouring clusters; ``stem_radius_m`` main-branch
#: radius; ``peduncle_length_m`` fruit-bearing branch from the main branch to the fork;
#: ``leaves_per_stem`` leaves per main branch; ``occlusion_rate`` chance of a leaf in front of
#: a cluster. ``ambient``/``sun``/``exposure`` are the "normal" light; the other conditions use
#: :data:`_LIGHT_RANGES`.
LYCHEE_PARAMS = dict(
    row_distance_m=(0.5, 0.95),
    far_row_offset_m=(0.6, 1.5),
    trusses_per_stem=(2, 5),
    stem_spacing_m=(0.12, 0.35),
    stem_radius_m=(0.008, 0.018),
    fruits_per_truss=(3, 15),
    fruit_radius_m=(0.014, 0.020),
    peduncle_length_m=(0.05, 0.15),
    leaves_per_stem=(3, 6),
    leaflets_per_leaf=(4, 8),
    leaflet_length_m=(0.06, 0.14),
    occlusion_rate=0.4,
    working_distance_m=(0.3, 1.2),
)

#: (ambient, sun, exposure, colour-noise sigma) ranges of the non-normal light conditions.
_LIGHT_RANGES = {
    "low": ((0.12, 0.3), (0.1, 0.45), (0.45, 0.7), (3.0, 7.0)),
    "strong": ((0.4, 0.7), (1.6, 2.5), (1.1, 1.45), (1.0, 3.0)),
    "shadow": ((0.3, 0.55), (0.9, 1.4), (0.85, 1.15), (1.0, 4.0)),
}
# Linear-RGB albedos: red, dark red, pinkish and yellowish fruit, with draw probabilities.
_FRUIT_COLOURS = (("red", (0.42, 0.03, 0.035), 0.55), ("dark", (0.22, 0.012, 0.02), 0.30),
                  ("pink", (0.55, 0.13, 0.12), 0.10),
                  ("yellow", (0.48, 0.28, 0.06), 0.05))  # fmt: skip
_BARK = np.array([0.13, 0.10, 0.075])
_TWIG = np.array([0.15, 0.12, 0.06])
_LEAF = np.array([0.03, 0.085, 0.018])
_DOWN = np.array([0.0, 1.0, 0.0])


@dataclass
class LycheeFruit:
    """One lychee: frame-wide ``index``, its cluster, instance, centre (3,) m, radius m."""

    index: int
    cluster: int
    inst: int
    center: np.ndarray
    radius: float
    colour: str


@dataclass
class LycheeCluster:
    """One cluster (panicle). ``fork`` (3,) is the cutting point (seed 003 §3.4, Fig. 25a);
    ``bearing`` (N, 3) the fruit-bearing branch's centreline from the main branch to the fork;
    ``sub_branches`` their centrelines, fork end first. ``background``: far canopy, unlabelled."""

    index: int
    background: bool
    fork: np.ndarray
    bearing: np.ndarray
    sub_branches: list[np.ndarray]
    bearing_inst: int
    sub_inst: int
    pedicel_inst: int
    fruits: list[LycheeFruit] = field(default_factory=list)

    @property
    def woody_ids(self) -> tuple[int, int, int]:
        return self.bearing_inst, self.sub_inst, self.pedicel_inst


@dataclass
class LycheeScene(Scene):
    """A :class:`Scene` with the lychee records, the light condition and the look seeds."""

    clusters: list[LycheeCluster] = field(default_factory=list)
    fruits: list[LycheeFruit] = field(default_factory=list)
    light: str = "normal"
    shadow_strength: float = 0.0  #: linear-light factor inside the canopy shadow (shadow only)
    look_seed: int = 0  #: seeds the fruit-skin speckle and the shadow pattern


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi))


def _int(rng: np.random.Generator, lo_hi: tuple[int, int]) -> int:
    return int(rng.integers(lo_hi[0], lo_hi[1] + 1))


def _draw_light(scene: LycheeScene, params: SynthParams, rng: np.random.Generator) -> None:
    names = list(LIGHT_SHARES)
    p = np.array([LIGHT_SHARES[n] for n in names])
    scene.light = names[int(rng.choice(len(names), p=p / p.sum()))]
    light = sample_lighting(params, rng)
    if scene.light in _LIGHT_RANGES:
        amb, sun, exp, noise = _LIGHT_RANGES[scene.light]
        light.ambient, light.sun = _u(rng, amb), _u(rng, sun)
        light.exposure, light.color_noise = _u(rng, exp), _u(rng, noise)
        if scene.light == "strong":  # low, side-on sun: hard contrast
            az = rng.uniform(-np.pi, np.pi)
            light.sun_dir = _unit(np.array([np.cos(az), -rng.uniform(0.2, 0.6), -0.3]))
    scene.shadow_strength = _u(rng, (0.15, 0.4)) if scene.light == "shadow" else 0.0
    scene.lighting = light


def _main_branch(scene: Scene, rng: np.random.Generator, params: SynthParams, z: float,
                 half_w: float, half_h: float, k: int) -> np.ndarray:  # fmt: skip
    """A thick woody branch across the upper view (``k`` = 1: a second, partial one)."""
    y_mid = -half_h * (rng.uniform(0.4, 0.9) if k == 0 else rng.uniform(0.2, 0.75))
    slope = rng.uniform(-0.3, 0.3) if rng.random() < 0.7 else rng.uniform(-0.7, 0.7)
    x0, x1 = -1.5 * half_w, 1.5 * half_w
    if k == 1:  # enters from one side and ends inside the view
        side = 1.0 if rng.random() < 0.5 else -1.0
        x0, x1 = sorted((side * 1.5 * half_w, side * rng.uniform(-0.3, 0.4) * half_w))
    xs = np.linspace(x0, x1, 9)
    ys = y_mid + slope * xs + rng.normal(0, 0.006, 9) + 0.08 * ((xs / (1.5 * half_w)) ** 2 - 0.3)
    zs = z + rng.normal(0, 0.01, 9) + rng.uniform(-0.1, 0.1) * xs
    poly = np.stack([xs, ys, zs], axis=1)
    g = rng.uniform(0.8, 1.3) * rng.uniform(0.92, 1.08, 3)
    inst = scene.add_instance(STEM, Material(tuple(np.clip(_BARK * g, 0, 1)), 0.03, 8.0))
    add_tube(scene, poly, _u(rng, params.stem_radius_m), inst)
    return poly


def _on_branch(poly: np.ndarray, x: float) -> np.ndarray | None:
    """Point of a (roughly x-monotone) branch polyline at ``x``; None outside its x range."""
    if not poly[0, 0] <= x <= poly[-1, 0]:
        return None
    i = int(np.clip(np.searchsorted(poly[:, 0], x) - 1, 0, len(poly) - 2))
    t = (x - poly[i, 0]) / max(poly[i + 1, 0] - poly[i, 0], 1e-9)
    return poly[i] + t * (poly[i + 1] - poly[i])


def _leaf_material(rng: np.random.Generator) -> Material:
    alb = _LEAF * rng.uniform(0.8, 1.3) * rng.uniform(0.9, 1.1, 3)
    return Material(tuple(np.clip(alb, 0, 1)), float(rng.uniform(0.25, 0.45)),
                    float(rng.uniform(25, 50)), texture=1)  # fmt: skip


def _leaflet(scene: Scene, rng: np.random.Generator, inst: int, origin: np.ndarray,
             e_u: np.ndarray, face: np.ndarray, length: float) -> None:  # fmt: skip
    """An elongated elliptic, entire-margined leaflet (lychee) along ``e_u``, facing ``face``."""
    e_u = _unit(e_u)
    e_v = _cross(face, e_u)
    if float(np.linalg.norm(e_v)) < 1e-3:
        e_v = _cross([0.0, 0.0, -1.0], e_u)
    scene.leaflets.append(Leaflet(inst, np.asarray(origin, dtype=np.float64), e_u, _unit(e_v),
                                  float(length), float(length * rng.uniform(0.14, 0.2)),
                                  curl=float(rng.uniform(-15, 15)),
                                  droop=float(rng.uniform(-4, 4)), serration=0.0,
                                  phase=float(rng.uniform(0, 6.28))))  # fmt: skip


def _compound_leaf(scene: Scene, rng: np.random.Generator, params: SynthParams,
                   attach: np.ndarray) -> None:  # fmt: skip
    """A pinnate lychee leaf: a twig from ``attach`` with pairs of leaflets."""
    ang = rng.uniform(0, 2 * np.pi)
    out = _unit(np.array([np.cos(ang), rng.uniform(-0.6, 0.5), np.sin(ang) * 0.6 - 0.4]))
    length = rng.uniform(0.08, 0.2)
    p0 = np.asarray(attach, dtype=np.float64)
    poly = _bezier(p0, p0 + out * length * 0.5 - _DOWN * 0.02, p0 + out * length, 4)
    twig = scene.add_instance(PETIOLE, Material(tuple(_TWIG * 1.1), 0.03, 8.0))
    add_tube(scene, poly, 0.0016, twig)
    inst = scene.add_instance(LEAF, _leaf_material(rng))
    face = _unit(np.array([rng.normal(0, 0.4), rng.uniform(-0.8, 0.1), rng.uniform(-1.0, -0.3)]))
    n = _int(rng, params.leaflets_per_leaf)
    total = float(np.linalg.norm(np.diff(poly, axis=0), axis=1).sum())
    for j in range(n):
        s = total if j == n - 1 else total * (0.3 + 0.65 * (j // 2) / max(n // 2, 1))
        base = polyline_points(poly, s)[0]
        side = _cross(face, out) * (1.0 if j % 2 == 0 else -1.0)
        d = out if j == n - 1 else side + out * rng.uniform(0.3, 0.8)
        _leaflet(scene, rng, inst, base, d + rng.normal(0, 0.15, 3),
                 face + rng.normal(0, 0.25, 3), _u(rng, params.leaflet_length_m))  # fmt: skip


def _separate(c: np.ndarray, r: np.ndarray, floor_y: np.ndarray, overlap: float = 0.1,
              planar: bool = False, iters: int = 20) -> None:  # fmt: skip
    """Push fruit centres ``c`` (n, 3) apart in place until they interpenetrate by at most
    ``overlap`` of the sum of their radii (packed, not merged; negative: gaps), keeping
    ``c[:, 1] >= floor_y``. ``planar``: distances in x, y only (apart as seen by the camera)."""
    for _ in range(iters):
        d = c[:, None] - c[None]
        if planar:
            d[..., 2] = 0.0
        dist = np.sqrt((d * d).sum(-1)) + np.eye(len(c))
        push = np.clip((r[:, None] + r[None]) * (1.0 - overlap) - dist, 0, None)
        np.fill_diagonal(push, 0.0)
        if not push.any():
            return
        c += 0.5 * ((push / dist)[..., None] * d).sum(1)
        c[:, 1] = np.maximum(c[:, 1], floor_y)


def _cluster(scene: LycheeScene, rng: np.random.Generator, params: SynthParams,
             attach: np.ndarray, fork: np.ndarray, background: bool,
             loose: bool = False) -> LycheeCluster:  # fmt: skip
    """Fruit-bearing branch ``attach`` -> ``fork``, its sub-branches, pedicels and fruits;
    ``loose``: at most 6 fruits, spread sideways with gaps between them."""
    ci = len(scene.clusters)
    row = 1 if background else 0
    g = rng.uniform(0.85, 1.25) * rng.uniform(0.92, 1.08, 3)
    wood = Material(tuple(np.clip(_TWIG * g, 0, 1)), 0.04, 8.0)
    bow = np.array([rng.normal(0, 0.015), 0.0, rng.normal(0, 0.01)])
    bearing = _bezier(attach, (attach + fork) / 2 + bow, fork, 6)
    i_b = scene.add_instance(PEDUNCLE, wood, row=row, bunch=ci)
    i_s = scene.add_instance(RACHIS, wood, row=row, bunch=ci)
    i_p = scene.add_instance(PEDICEL, wood, row=row, bunch=ci)
    rb = rng.uniform(0.0015, 0.003)
    add_tube(scene, bearing, rb, i_b)
    n = _int(rng, params.fruits_per_truss)
    n = min(n, max(6, params.fruits_per_truss[0])) if loose else n
    m = min(int(rng.integers(2, 5)), n)
    radius = _u(rng, params.fruit_radius_m)
    r = np.clip(radius * rng.uniform(0.9, 1.1, n), *params.fruit_radius_m)
    which = np.sort(np.concatenate([np.arange(m), rng.integers(0, m, n - m)]))
    phi0 = rng.uniform(0, 2 * np.pi)
    subs, attach_pts, dirs = [], np.zeros((n, 3)), np.zeros((n, 3))
    for j in range(m):
        phi = phi0 + 2 * np.pi * j / m + rng.normal(0, 0.4)
        horiz = np.array([np.cos(phi), 0.0, (0.25 if loose else 0.6) * np.sin(phi)])
        d = _unit(_DOWN * rng.uniform(0.8, 1.4) + horiz * rng.uniform(0.5, 1.0))
        k_j = int((which == j).sum())
        length = max(rng.uniform(0.03, 0.05) + 0.006 * k_j, (0.03 + radius) / d[1])
        end = fork + d * length
        sub = _bezier(fork, fork + d * length * 0.5 + horiz * 0.006, end, 6)
        add_tube(scene, sub, rb * rng.uniform(0.6, 0.8), i_s)
        subs.append(sub)
        # fruits hang from where the sub-branch has dropped below the fork by >= 1 cm + r
        seg = np.linalg.norm(np.diff(sub, axis=0), axis=1)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        ok = sub[:, 1] - fork[1] >= FORK_CLEARANCE_M + radius
        s0 = cum[int(np.argmax(ok))] if ok.any() else cum[-1]
        s = s0 + (cum[-1] - s0) * (np.arange(k_j) + 0.5) / k_j + rng.normal(0, 0.003, k_j)
        attach_pts[which == j] = polyline_points(sub, s)
        dirs[which == j] = horiz * 0.8 + _DOWN * 0.6
    dirs += rng.normal(0, 0.35, (n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs[:, 1] = np.abs(dirs[:, 1])
    centre = attach_pts + dirs * (rng.uniform(0.004, 0.012, n) + r)[:, None]
    # clearance below the fork in 3D and in the image (perspective can lift a near fruit's top)
    floor_y = fork[1] + FORK_CLEARANCE_M + r
    centre[:, 1] = np.maximum(centre[:, 1], floor_y)
    _separate(centre, r, floor_y, overlap=-0.2 if loose else 0.1, planar=loose)
    v_fork = scene.fy * fork[1] / fork[2]
    for i in range(n):
        dd = float(np.hypot(centre[i, 1], centre[i, 2]))
        top = np.tan(np.arctan2(centre[i, 1], centre[i, 2]) - np.arcsin(r[i] * 1.05 / dd))
        gap = (scene.fy * top - v_fork) - FORK_CLEARANCE_PX
        if gap < 0:
            centre[i, 1] += -gap * centre[i, 2] / scene.fy * 1.2 + 1e-4
    names = [c[0] for c in _FRUIT_COLOURS]
    probs = np.array([c[2] for c in _FRUIT_COLOURS])
    colour = rng.choice(len(names), n, p=probs / probs.sum())
    jitter = rng.uniform(0.85, 1.15, (n, 3))
    spec, shin = rng.uniform(0.15, 0.35, n), rng.uniform(12, 30, n)
    bunch = Bunch(ci, row, 0, bearing, fork.copy(), float(np.linalg.norm(
        np.diff(bearing, axis=0), axis=1).sum()), peduncle_ids=[i_b])  # fmt: skip
    bunch.instance_ids += [i_b, i_s, i_p]
    cl = LycheeCluster(ci, background, fork.copy(), bearing, subs, i_b, i_s, i_p)
    for i in range(n):
        to_c = _unit(centre[i] - attach_pts[i])
        if not background:
            scene.capsules.append(Capsule(i_p, attach_pts[i], centre[i] - to_c * r[i] * 0.9,
                                          float(rng.uniform(0.0008, 0.0011))))  # fmt: skip
        alb = np.clip(np.array(_FRUIT_COLOURS[colour[i]][1]) * jitter[i], 0, 1)
        i_f = scene.add_instance(FRUIT, Material(tuple(alb), float(spec[i]), float(shin[i])),
                                 row=row, bunch=ci, fruit=i)  # fmt: skip
        scene.spheres.append(Sphere(i_f, centre[i].copy(), float(r[i])))
        bunch.fruits.append(FruitRecord(i_f, centre[i].copy(), float(r[i]), "red"))
        bunch.instance_ids.append(i_f)
        f = LycheeFruit(len(scene.fruits), ci, i_f, centre[i].copy(), float(r[i]), names[colour[i]])
        cl.fruits.append(f)
        scene.fruits.append(f)
    scene.bunches.append(bunch)
    scene.clusters.append(cl)
    return cl


def _covering_leaf(scene: Scene, rng: np.random.Generator, point: np.ndarray) -> None:
    """A leaflet between the camera and ``point``, its blade near the viewing ray."""
    ray = _unit(point)
    centre = point - ray * rng.uniform(0.02, 0.08) + rng.normal(0, 0.012, 3)
    ang = rng.uniform(0, 2 * np.pi)
    e_u = _unit(_cross(ray, [np.cos(ang), np.sin(ang), 0.0]))
    length = rng.uniform(0.06, 0.12)
    inst = scene.add_instance(LEAF, _leaf_material(rng))
    face = -ray + rng.normal(0, 0.3, 3)
    _leaflet(scene, rng, inst, centre - e_u * length * 0.45, e_u, face, length)


def _cluster_xs(rng: np.random.Generator, params: SynthParams, half_w: float) -> list[float]:
    """Horizontal positions of the near clusters: spacing ``stem_spacing_m`` (1 in 5 closer,
    6-12 cm, so that clustering is not trivial), fitted into the view."""
    n = _int(rng, params.trusses_per_stem)
    gaps = [_u(rng, params.stem_spacing_m) if rng.random() < 0.8 else rng.uniform(0.06, 0.12)
            for _ in range(n - 1)]  # fmt: skip
    while len(gaps) > 1 and sum(gaps) > 1.7 * half_w:
        gaps.pop()
    xs = np.concatenate([[0.0], np.cumsum(gaps)])
    slack = max(1.7 * half_w - xs[-1], 0.0)
    return (xs - xs[-1] / 2 + rng.uniform(-0.5, 0.5) * slack).tolist()


def generate_lychee_scene(params: SynthParams, rng: np.random.Generator) -> LycheeScene:
    """Draw one lychee orchard scene (module docstring); uses ``params`` as given
    (:data:`LYCHEE_PARAMS` holds the defaults ``pickpoint synth --task lychee`` applies)."""
    scene = LycheeScene.empty(params)
    z0, z_far = plant_rows(scene, params, rng)
    half_w, half_h = z0 * params.width / 2 / scene.fx, z0 * params.height / 2 / scene.fy
    _draw_light(scene, params, rng)
    scene.look_seed = int(rng.integers(0, 2**31 - 1))
    z_main = z0 + rng.uniform(0.02, 0.08)
    mains = [_main_branch(scene, rng, params, z_main + 0.04 * k, half_w, half_h, k)
             for k in range(1 if rng.random() < 0.6 else 2)]  # fmt: skip
    loose = rng.random() < 0.3  # sparse clusters: frames without fruit-fruit occlusion
    for x in _cluster_xs(rng, params, half_w):
        x_a = x + rng.uniform(-0.03, 0.03)
        pts = [p for p in (_on_branch(b, x_a) for b in mains) if p is not None]
        if not pts:  # cannot happen with the full-width first branch; kept as a guard
            continue
        attach = pts[int(rng.integers(len(pts)))] + np.array([0.0, 0.0, -0.006])
        z_c = z0 + rng.normal(0, 0.03)
        fork = np.array([x + rng.normal(0, 0.01), attach[1] + _u(rng, params.peduncle_length_m),
                         z_c])  # fmt: skip
        cl = _cluster(scene, rng, params, attach, fork, background=False, loose=loose)
        if rng.random() < params.occlusion_rate:
            pick = cl.fruits[int(rng.integers(len(cl.fruits)))].center
            _covering_leaf(scene, rng, cl.fork if rng.random() < 0.3 else pick)
        if rng.random() < 0.5:  # leaves at the cluster's base
            _compound_leaf(scene, rng, params, attach)
    for b in mains:
        for _ in range(_int(rng, params.leaves_per_stem)):
            p = _on_branch(b, rng.uniform(b[0, 0], b[-1, 0]))
            _compound_leaf(scene, rng, params, p)
    for _ in range(int(rng.integers(2, 6))):  # leaves of twigs out of view, anywhere
        p = np.array([rng.uniform(-1.1, 1.1) * half_w, rng.uniform(-1.1, 1.1) * half_h,
                      z0 + rng.uniform(-0.12, 0.1)])  # fmt: skip
        _compound_leaf(scene, rng, params, p)
    # background canopy: a branch, far clusters (never labelled) and leaves
    fw, fh = z_far * params.width / 2 / scene.fx, z_far * params.height / 2 / scene.fy
    far = _main_branch(scene, rng, params, z_far, fw, fh, 0)
    for _ in range(int(rng.integers(1, 4))):
        attach = _on_branch(far, rng.uniform(-fw, fw))
        fork = attach + np.array([rng.normal(0, 0.01), _u(rng, params.peduncle_length_m), -0.01])
        _cluster(scene, rng, params, attach, fork, background=True)
    for _ in range(int(rng.integers(3, 7))):
        p = np.array([rng.uniform(-fw, fw), rng.uniform(-fh, fh), z_far + rng.normal(0, 0.1)])
        _compound_leaf(scene, rng, params, p)
    return scene
