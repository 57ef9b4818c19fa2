"""Large-tomato greenhouse scenes for the seed 001 task (YOLO-TMPPD).

Seed 001 §2.1 photographs large tomatoes ("Hard Pink 8") on planting frames from 200-1000 mm,
at four ripening stages (§2.2: green and colour-change unpickable, firm and fully ripe
pickable), in six kinds of difficulty: background, shooting angle, light, range, ripeness and
fruit pose. This module builds such scenes from the same primitives and renderer as the
cherry-tomato scenes of :mod:`pickpoint.data.synth.scene` (main stems, compound leaves,
lighting, the depth sensor), with trusses of 2-5 large fruits instead of cherry bunches:

* each fruit hangs on its own **pedicel** from the truss's rachis; the pedicel has a visible
  knuckle (the abscission node, seed 001 §2.2 "the flower stalks have more obvious node
  features"), which is keypoint **p1**, the picking (cut) point;
* the fruit is a sphere of radius 25-42 mm whose axis (calyx -> bottom) hangs downwards with a
  random tilt (the "diversity of poses", §2.1 (f)); **p2** is the calyx-fruit union (the top of
  the fruit on that axis), **p3** the centre, **p4** the bottom (the opposite pole);
* a star of five sepals and a small green disc mark the calyx;
* a leaf covers some pedicels by construction (``SynthParams.occlusion_rate``), so that p1 is
  hidden (``pi_NO``, §2.2) as in the occluded cases of Fig. 2.

Every keypoint is kept in 3D (camera frame, metres) in :class:`TomatoRecord`; the labels are
made from the instance buffer by :mod:`pickpoint.data.tomato_task`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickpoint.data.synth.scene import (
    _STEM_ALBEDO,
    CALYX,
    FRUIT,
    PEDICEL,
    PEDUNCLE,
    RACHIS,
    Bunch,
    Capsule,
    FruitRecord,
    Material,
    Scene,
    Sphere,
    SynthParams,
    _bezier,
    _cross,
    _unit,
    add_covering_leaf,
    add_leaf,
    add_stem,
    add_tube,
    plant_rows,
    polyline_points,
    sample_lighting,
    stem_point,
    stem_positions,
)

__all__ = [
    "PICKABLE_STAGES",
    "TOMATO_PARAMS",
    "TOMATO_STAGES",
    "TomatoRecord",
    "generate_tomato_scene",
]

#: Ripening stages of seed 001 §2.2, least ripe first.
TOMATO_STAGES = ("green", "turning", "firm", "ripe")
#: Stages labelled pickable (seed 001 §2.2: "firm and finished stages marked as pickable").
PICKABLE_STAGES = ("firm", "ripe")
# Linear-RGB albedos of a pink-fruited variety ("Hard Pink 8", seed 001 §2.1).
_STAGE_ALBEDO = {
    "green": (0.20, 0.34, 0.06),
    "turning": (0.50, 0.36, 0.09),  # colour change: yellow-orange with pink
    "firm": (0.58, 0.16, 0.10),  # pink
    "ripe": (0.50, 0.05, 0.045),  # deep pink-red
}
_CALYX_ALBEDO = (0.07, 0.20, 0.03)

#: The defaults of :class:`SynthParams` adapted to seed 001's large tomatoes (§2.1: 200-1000 mm
#: camera distance). ``fruits_per_truss`` and ``fruit_radius_m`` describe the large fruit;
#: ``peduncle_length_m`` is the truss's peduncle (the pedicels are drawn per fruit).
TOMATO_PARAMS = dict(
    row_distance_m=(0.40, 0.85),
    fruits_per_truss=(2, 5),
    fruit_radius_m=(0.025, 0.042),
    peduncle_length_m=(0.04, 0.07),
    trusses_per_stem=(1, 2),
    stem_spacing_m=(0.22, 0.38),
    occlusion_rate=0.2,
    working_distance_m=(0.20, 1.00),
)


@dataclass
class TomatoRecord:
    """One large tomato: its instances and its four keypoints in 3D (camera frame, metres).

    ``keypoints_xyz`` is (4, 3): p1 pedicel node, p2 calyx-fruit union, p3 centre, p4 bottom
    (seed 001 §2.2). ``pedicel`` is the pedicel's centreline (N, 3), rachis end first.
    """

    index: int
    bunch: int
    row: int
    stage: str
    center: np.ndarray
    radius: float
    axis: np.ndarray  # unit, calyx -> bottom
    keypoints_xyz: np.ndarray
    pedicel: np.ndarray
    fruit_inst: int
    calyx_inst: int
    pedicel_inst: int

    @property
    def pickable(self) -> bool:
        return self.stage in PICKABLE_STAGES


def _stage_of(score: float) -> str:
    return TOMATO_STAGES[int(np.clip(np.floor(score * 4.0), 0, 3))]


def add_tomato_truss(
    scene: Scene,
    rng: np.random.Generator,
    params: SynthParams,
    attach: np.ndarray,
    row: int,
    stem: int,
    detail: bool = True,
) -> list[TomatoRecord]:
    """A truss of 2-5 large tomatoes: peduncle, rachis, and per fruit a pedicel with a knuckle,
    a calyx and the fruit. Appends a :class:`~pickpoint.data.synth.scene.Bunch` (so the shared
    labeller sees the fruits) and returns the tomatoes' records."""
    b_index = len(scene.bunches)
    ang = rng.uniform(-1.0, 1.0)
    out_dir = _unit(np.array([np.sin(ang), 0.0, -np.cos(ang)]))
    down = np.array([0.0, 1.0, 0.0])
    side = _unit(_cross(down, out_dir))
    n = int(rng.integers(params.fruits_per_truss[0], params.fruits_per_truss[1] + 1))
    radius = rng.uniform(*params.fruit_radius_m)
    length = rng.uniform(*params.peduncle_length_m)
    p0 = np.asarray(attach, dtype=np.float64)
    ped = _bezier(p0, p0 + out_dir * length * 0.7 - down * length * 0.2,
                  p0 + out_dir * length + down * length * 0.3, 5)  # fmt: skip
    stem_mat = Material(
        tuple(np.clip(np.array(_STEM_ALBEDO) * rng.uniform(0.9, 1.3), 0, 1)), 0.05, 10.0
    )
    bunch = Bunch(b_index, row, stem, ped, ped[2].copy(), 0.0)
    inst_ped = scene.add_instance(PEDUNCLE, stem_mat, row=row, bunch=b_index)
    add_tube(scene, ped, rng.uniform(0.003, 0.004), inst_ped)
    bunch.peduncle_ids.append(inst_ped)
    bunch.instance_ids.append(inst_ped)
    # rachis zig-zags down and away; fruits alternate sides along it
    rachis_len = max(0.06, n * radius * 2.0)
    r0 = ped[-1]
    r2 = r0 + down * rachis_len * 0.8 + out_dir * rachis_len * rng.uniform(0.2, 0.6)
    rachis = _bezier(r0, (r0 + r2) / 2 + side * rng.normal(0, 0.2) * rachis_len, r2, 4)
    inst_r = scene.add_instance(RACHIS, stem_mat, row=row, bunch=b_index)
    add_tube(scene, rachis, 0.0028, inst_r)
    bunch.instance_ids.append(inst_r)
    total = float(np.linalg.norm(np.diff(rachis, axis=0), axis=1).sum())
    score0 = rng.uniform(*params.ripeness_stage)
    records: list[TomatoRecord] = []
    for k in range(n):
        base = polyline_points(rachis, total * (0.1 + 0.9 * (k + 0.5) / n))[0]
        sgn = 1.0 if k % 2 == 0 else -1.0
        d = _unit(sgn * side * rng.uniform(0.5, 1.0) + out_dir * rng.uniform(0.1, 0.5)
                  + down * rng.uniform(0.2, 0.9))  # fmt: skip
        ped_len = rng.uniform(0.022, 0.038)
        knuckle = base + d * ped_len * rng.uniform(0.35, 0.55)
        tip = base + d * ped_len
        # the fruit hangs: its axis is mostly downwards, tilted by the pedicel and at random
        axis = _unit(down * rng.uniform(0.7, 1.2) + d * rng.uniform(0.1, 0.4)
                     + rng.normal(0.0, 0.25, 3))  # fmt: skip
        r = radius * rng.uniform(0.88, 1.12)
        centre = tip + axis * r * 0.97
        top, bottom = centre - axis * r, centre + axis * r
        # ripening proceeds from the proximal end of the truss (older fruit ripen first)
        stage = _stage_of(score0 + 0.35 * (1.0 - k / max(n - 1, 1)) - 0.15 + rng.normal(0, 0.1))
        inst_p = scene.add_instance(PEDICEL, stem_mat, row=row, bunch=b_index)
        inst_c = scene.add_instance(CALYX, Material(_CALYX_ALBEDO, 0.03, 8.0), row=row,
                                    bunch=b_index)  # fmt: skip
        scene.capsules.append(Capsule(inst_p, base, tip, 0.0022))
        scene.spheres.append(Sphere(inst_p, knuckle, 0.0034))
        # calyx: a small disc at the top plus five sepals lying on the fruit
        scene.spheres.append(Sphere(inst_c, centre - axis * r * 0.93, r * 0.22))
        if detail:
            t1 = _unit(_cross(axis, [0.3, 0.1, 1.0]))
            t2 = _cross(axis, t1)
            phase = rng.uniform(0, 2 * np.pi)
            for s in range(5):
                a = phase + s * 2 * np.pi / 5
                tang = np.cos(a) * t1 + np.sin(a) * t2
                end = centre + r * 1.01 * _unit(-axis * 0.75 + tang * 0.66)
                scene.capsules.append(Capsule(inst_c, top - axis * 0.001, end, 0.0016))
        jitter = rng.uniform(0.88, 1.12, 3)
        alb = tuple(np.clip(np.array(_STAGE_ALBEDO[stage]) * jitter, 0, 1))
        inst_f = scene.add_instance(FRUIT, Material(alb, 0.6, float(rng.uniform(30, 80))),
                                    row=row, bunch=b_index, fruit=k)  # fmt: skip
        scene.spheres.append(Sphere(inst_f, centre, r))
        # the shared labeller keeps three ripeness names; map the four stages onto them
        ripeness = {"green": "green", "turning": "orange"}.get(stage, "red")
        bunch.fruits.append(FruitRecord(inst_f, centre, r, ripeness))
        bunch.instance_ids += [inst_p, inst_c, inst_f]
        records.append(
            TomatoRecord(
                index=len(scene.tomatoes) + len(records),
                bunch=b_index,
                row=row,
                stage=stage,
                center=centre,
                radius=float(r),
                axis=axis,
                keypoints_xyz=np.stack([knuckle, top, centre, bottom]),
                pedicel=np.stack([base, knuckle, tip]),
                fruit_inst=inst_f,
                calyx_inst=inst_c,
                pedicel_inst=inst_p,
            )
        )
    seg = np.linalg.norm(np.diff(ped, axis=0), axis=1)
    bunch.pick_arclength = float(0.5 * seg.sum())
    bunch.pick_point = polyline_points(ped, bunch.pick_arclength)[0]
    scene.bunches.append(bunch)
    scene.tomatoes.extend(records)
    return records


def generate_tomato_scene(params: SynthParams, rng: np.random.Generator) -> Scene:
    """Draw one random large-tomato scene (nearest row, far row, leaves, lighting).

    Uses ``params`` as given; :data:`TOMATO_PARAMS` holds the defaults ``pickpoint synth --task
    tomato`` applies on top of :class:`SynthParams`.
    """
    scene = Scene.empty(params)
    for row, z_row in enumerate(plant_rows(scene, params, rng)):
        half_h, xs = stem_positions(scene, params, rng, z_row)
        for si, xs_i in enumerate(xs):
            z_stem = z_row + rng.normal(0.0, 0.04)
            poly = add_stem(scene, rng, xs_i, z_stem, rng.uniform(0.007, 0.011), row)
            n_tr = int(rng.integers(params.trusses_per_stem[0], params.trusses_per_stem[1] + 1))
            for t in range(n_tr):
                y_att = rng.uniform(-half_h * 1.2, half_h * 0.2) + t * 0.2
                attach = stem_point(poly, y_att) + np.array([0.0, 0.0, -0.006])
                recs = add_tomato_truss(scene, rng, params, attach, row, si, detail=row == 0)
                if row == 0:
                    for rec in recs:
                        if rng.random() < params.occlusion_rate:
                            add_covering_leaf(scene, rng, rec.keypoints_xyz[0],
                                              gap_m=rng.uniform(0.01, 0.05),
                                              length=rng.uniform(0.05, 0.1))  # fmt: skip
            n_lv = int(rng.integers(params.leaves_per_stem[0], params.leaves_per_stem[1] + 1))
            if row > 0:
                n_lv = (n_lv + 1) // 2
            for _ in range(n_lv):
                add_leaf(scene, rng, params, stem_point(poly, rng.uniform(-half_h, half_h)), row)
    scene.lighting = sample_lighting(params, rng)
    return scene
