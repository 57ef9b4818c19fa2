"""Scene generator, renderer, depth model and exact labels."""

from __future__ import annotations

import numpy as np
import pytest

from pickpoint.data.synth import (
    NON_PICKABLE,
    PICKABLE,
    SceneGenerator,
    SynthParams,
    make_labels,
    render,
    rle_decode,
    rle_encode,
)
from pickpoint.data.synth.render import sensor_depth
from pickpoint.data.synth.scene import (
    PEDUNCLE,
    Scene,
    add_covering_leaf,
    add_stem,
    add_truss,
)
from pickpoint.errors import ConfigError
from pickpoint.rgbd import back_project, project


def _two_truss_scene(params: SynthParams, cover: tuple[bool, bool], z: float = 0.5) -> Scene:
    """One stem, two trusses pointing at the camera; a leaf over the peduncles in ``cover``."""
    rng = np.random.default_rng(7)
    scene = Scene.empty(params)
    scene.row_depths_m = [z]
    for x, c in zip((-0.09, 0.09), cover, strict=True):
        poly = add_stem(scene, rng, x, z, 0.006, row=0)
        attach = poly[np.argmin(np.abs(poly[:, 1] + 0.06))] + np.array([0.0, 0.0, -0.004])
        attach[1] = -0.06
        out = np.array([np.sign(x), 0.0, -0.35])  # sideways: peduncle across the view
        b = add_truss(scene, rng, params, attach, 0, 0, out_dir=out, n_fruits=10, stage=0.8)
        if c:
            add_covering_leaf(scene, rng, b.pick_point, gap_m=0.03, length=0.09)
            b.covered_by_construction = True
    return scene


@pytest.fixture(scope="module")
def params() -> SynthParams:
    return SynthParams(width=320, height=240, motion_blur_prob=0.0)


def test_leaf_over_peduncle_makes_bunch_non_pickable(params: SynthParams) -> None:
    gen = SceneGenerator(params, seed=0)
    for cover in ((True, False), (False, True)):
        scene = _two_truss_scene(params, cover)
        frame = gen.render_scene(scene, np.random.default_rng(0))
        classes = [b.cls for b in frame.labels.bunches]
        assert classes == [NON_PICKABLE if c else PICKABLE for c in cover]
        for b, c in zip(frame.labels.bunches, cover, strict=True):
            assert b.labelled, b.reason
            assert b.visibility == (1 if c else 2)


def test_uncovered_pick_point_lies_on_its_peduncle(params: SynthParams) -> None:
    scene = _two_truss_scene(params, (False, False))
    frame = SceneGenerator(params).render_scene(scene, np.random.default_rng(0))
    for b, rec in zip(frame.labels.bunches, scene.bunches, strict=True):
        u, v = np.rint(b.pick_uv).astype(int)
        owner = frame.instances[v, u]
        assert scene.instances[owner].kind == PEDUNCLE and owner in rec.peduncle_ids
        # exact depth at that pixel is the peduncle's front surface (radius <= 3 mm)
        z = frame.render.depth_true_m[v, u]
        assert rec.pick_point[2] - 0.0035 <= z <= rec.pick_point[2] + 1e-3


def test_projected_3d_picking_point_equals_2d_label(small_frames: list) -> None:
    checked = 0
    for f in small_frames:
        for b in f.labels.labelled:
            uv = project(np.array([b.pick_xyz_m]), f.intrinsics)[0]
            np.testing.assert_allclose(uv, b.pick_uv, atol=1e-9)
            if b.visibility == 2:
                x0, y0, x1, y1 = b.box_xyxy
                assert x0 <= uv[0] + 0.5 <= x1 and y0 <= uv[1] + 0.5 <= y1
                xyz = back_project(uv[None], np.array([b.pick_xyz_m[2]]), f.intrinsics)[0]
                np.testing.assert_allclose(xyz, b.pick_xyz_m, atol=1e-9)
                checked += 1
    assert checked >= 3


def test_far_row_and_out_of_range_bunches_are_not_labelled(small_frames: list) -> None:
    lo, hi = SynthParams().working_distance_m
    far = 0
    for f in small_frames:
        for b in f.labels.bunches:
            if b.row != 0:
                assert not b.labelled and b.reason == "not on the nearest row"
                far += 1
            if b.labelled:
                assert lo <= b.pick_xyz_m[2] <= hi
    assert far > 0
    # a truss of the nearest row placed beyond the working distance
    p = SynthParams(width=160, height=120)
    scene = _two_truss_scene(p, (False, False), z=1.3)
    frame = SceneGenerator(p).render_scene(scene, np.random.default_rng(0))
    assert all(not b.labelled and "working distance" in b.reason for b in frame.labels.bunches)


def test_bunch_box_is_tight_box_of_visible_pixels(small_frames: list) -> None:
    from pickpoint.data.synth.scene import BUNCH_KINDS

    f = small_frames[0]
    lut = f.scene.lookup_tables()
    for b in f.labels.bunches:
        if b.box_xyxy is None or b.cls != NON_PICKABLE:
            continue
        own = np.isin(lut["kind"], BUNCH_KINDS) & (lut["bunch"] == b.bunch)
        ys, xs = np.nonzero(own[f.instances])
        assert b.box_xyxy == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)


def test_fruit_labels_and_rle_masks(small_frames: list) -> None:
    f = small_frames[1]
    seen = 0
    for fr in f.labels.fruits:
        mask = f.instances == fr.inst
        assert mask.sum() == fr.visible_px
        if fr.visible_px:
            ys, xs = np.nonzero(mask)
            assert fr.box_xyxy == (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
            np.testing.assert_array_equal(rle_decode(rle_encode(mask)), mask)
            assert fr.ripeness in ("red", "orange", "green")
            seen += 1
    assert seen > 5


def test_rendered_buffers_are_consistent(small_frames: list) -> None:
    for f in small_frames:
        assert f.color.dtype == np.uint8 and f.color.shape == (240, 320, 3)
        assert f.depth_mm.dtype == np.uint16
        assert f.instances.max() < len(f.scene.instances)
        fg = f.instances > 0
        assert np.isfinite(f.render.depth_true_m[fg]).all()
        # depth readings agree with the exact depth except for noise, flying pixels and holes
        d = f.depth_mm.astype(np.float64) / 1000
        ok = (f.depth_mm > 0) & fg
        err = np.abs(d[ok] - f.render.depth_true_m[ok])
        assert np.median(err) < 0.005


def test_depth_noise_grows_with_distance_and_zero_beyond_range(rng: np.random.Generator) -> None:
    p = SynthParams(flying_pixel_prob=0.0, hole_prob=0.0)
    z = np.full((100, 200), 0.4, np.float32)
    z[:, 100:] = 1.8
    luma = np.ones_like(z)
    d = sensor_depth(z, luma, np.zeros_like(z), p, rng).astype(np.float64)
    s_near, s_far = d[:, :100].std(), d[:, 100:].std()
    assert s_far > 3 * s_near
    assert abs(d[:, :100].mean() - 400) < 1 and abs(d[:, 100:].mean() - 1800) < 2
    far = np.full((10, 10), p.depth_range_m[1] + 0.5, np.float32)
    assert not sensor_depth(far, np.ones_like(far), np.zeros_like(far), p, rng).any()
    assert not sensor_depth(
        np.full((4, 4), np.inf, np.float32), np.ones((4, 4)), np.zeros((4, 4)), p, rng
    ).any()


def test_depth_holes_on_dark_and_flying_pixels_at_edges(rng: np.random.Generator) -> None:
    p = SynthParams(hole_prob=1.0, flying_pixel_prob=1.0)
    z = np.full((60, 60), 0.5, np.float32)
    z[:, 30:] = 1.0
    luma = np.ones_like(z)
    luma[:10] = 0.0  # dark band
    d = sensor_depth(z, luma, np.zeros_like(z), p, rng)
    assert not d[:10].any()
    mid = d[20:, 26:34].astype(np.float64)
    between = (mid > 520) & (mid < 980)
    assert between[:, 3:5].any() and not between[:, :2].any() and not between[:, -2:].any()


def test_params_validation() -> None:
    with pytest.raises(ConfigError, match="fruits_per_truss"):
        SynthParams(fruits_per_truss=(20, 6))
    with pytest.raises(ConfigError, match="occlusion_rate"):
        SynthParams(occlusion_rate=1.5)
    with pytest.raises(ConfigError, match="unknown field"):
        SynthParams.from_dict({"fruits": 3})
    with pytest.raises(ConfigError, match="width"):
        SynthParams(width=3)
    p = SynthParams.from_dict(SynthParams().to_dict())
    assert p == SynthParams()


def test_generator_is_deterministic_per_index(small_params: SynthParams) -> None:
    a = SceneGenerator(small_params, seed=5).frame(2)
    b = SceneGenerator(small_params, seed=5).frame(2)
    c = SceneGenerator(small_params, seed=6).frame(2)
    np.testing.assert_array_equal(a.color, b.color)
    np.testing.assert_array_equal(a.depth_mm, b.depth_mm)
    assert not np.array_equal(a.color, c.color)
    with pytest.raises(ConfigError, match="seed"):
        SceneGenerator(small_params, seed=-1)


def test_render_and_labels_are_separate_steps(small_params: SynthParams) -> None:
    from pickpoint.data.synth import generate_scene

    rng = np.random.default_rng(0)
    scene = generate_scene(small_params, rng)
    out = render(scene, small_params, rng)
    labels = make_labels(scene, out, small_params)
    assert len(labels.bunches) == len(scene.bunches)


def _exact_hits(scene: Scene, dist2_fn) -> np.ndarray:  # noqa: ANN001
    u = (np.arange(scene.width) - scene.cx) / scene.fx
    v = (np.arange(scene.height) - scene.cy) / scene.fy
    d = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((scene.height, scene.width))),
                 axis=-1)  # fmt: skip
    return dist2_fn(d / np.linalg.norm(d, axis=-1, keepdims=True))


@pytest.mark.parametrize("center", [(0.0, 0.0, 0.4), (0.22, 0.15, 0.5), (-0.23, -0.16, 0.45)])
def test_sphere_silhouette_and_depth_are_exact(center: tuple) -> None:
    import importlib

    from pickpoint.data.synth.scene import FRUIT, Material, Sphere

    raster = importlib.import_module("pickpoint.data.synth.render").rasterize
    scene = Scene.empty(SynthParams())
    inst = scene.add_instance(FRUIT, Material((0.5, 0.1, 0.1)))
    c, r = np.array(center), 0.02
    scene.spheres.append(Sphere(inst, c, r))
    buf = raster(scene)
    exact = _exact_hits(scene, lambda dn: (c @ c) - (dn @ c) ** 2 < r * r)
    got = buf.inst == inst
    assert (got != exact).sum() <= 2  # float32 ties on the rim
    ys, xs = np.nonzero(got & exact)
    # depth z of the first hit along the ray: t * d_z with t = d.c - sqrt(r^2 - |c - (d.c) d|^2)
    d = np.stack([(xs - scene.cx) / scene.fx, (ys - scene.cy) / scene.fy, np.ones(xs.size)], 1)
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    b = dn @ c
    t = b - np.sqrt(np.maximum(r * r - ((c @ c) - b * b), 0))
    np.testing.assert_allclose(buf.z[ys, xs], t * dn[:, 2], atol=1e-4)  # float32 at the rim
    # normals are unit, equal (p - c) / r and face the viewing ray
    n = buf.n[:, ys, xs]
    np.testing.assert_allclose(np.linalg.norm(n, axis=0), 1.0, atol=1e-3)
    np.testing.assert_allclose(n.T, (d * buf.z[ys, xs][:, None] - c) / r, atol=5e-3)
    assert ((n.T * dn).sum(axis=1) < 1e-3).all()


def test_capsule_silhouette_is_exact() -> None:
    import importlib

    from pickpoint.data.synth.scene import STEM, Capsule, Material

    raster = importlib.import_module("pickpoint.data.synth.render").rasterize
    scene = Scene.empty(SynthParams(width=320, height=240))
    inst = scene.add_instance(STEM, Material((0.2, 0.3, 0.1)))
    a, b, r = np.array([-0.2, -0.1, 0.5]), np.array([0.15, 0.12, 0.6]), 0.01
    scene.capsules.append(Capsule(inst, a, b, r))

    def dist2(dn: np.ndarray) -> np.ndarray:
        # distance between the ray and the segment, by dense sampling of the segment
        ts = np.linspace(0, 1, 400)
        pts = a + ts[:, None] * (b - a)
        proj = np.einsum("hwk,nk->hwn", dn, pts)
        return ((pts * pts).sum(1) - proj**2).min(axis=-1) < r * r

    got = buf_inst = raster(scene).inst == inst
    exact = _exact_hits(scene, dist2)
    assert buf_inst.sum() > 500
    assert (got != exact).sum() <= 0.01 * exact.sum()


def test_rle_from_box_equals_full_rle(rng: np.random.Generator) -> None:
    from pickpoint.data.synth.labels import rle_encode_box

    for _ in range(30):
        h, w = rng.integers(5, 40, 2)
        full = np.zeros((h, w), bool)
        x0, y0 = rng.integers(0, w), rng.integers(0, h)
        x1, y1 = rng.integers(x0 + 1, w + 1), rng.integers(y0 + 1, h + 1)
        full[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0)) < 0.6
        assert rle_encode_box(full[y0:y1, x0:x1], x0, y0, h, w) == rle_encode(full)
        np.testing.assert_array_equal(rle_decode(rle_encode(full)), full)
