"""``pickpoint synth --task lychee`` (seed 003): labels, masks, cut points and the dataset files."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.data.formats.yolo_pose import DETECTION, read_labels
from pickpoint.data.lychee_task import (
    MIN_VISIBLE_FRACTION,
    MIN_VISIBLE_PX,
    LycheeGenerator,
    branch_mask,
    lychee_annotation,
    lychee_targets,
)
from pickpoint.data.lychee_writer import SEG_YAML
from pickpoint.data.synth import SynthParams
from pickpoint.data.synth.lychee_scene import (
    LYCHEE_PARAMS,
    WOODY_KINDS,
    LycheeCluster,
    LycheeFruit,
    LycheeScene,
    _leaflet,
)
from pickpoint.data.synth.scene import (
    FRUIT,
    KIND_NAMES,
    LEAF,
    PEDICEL,
    PEDUNCLE,
    RACHIS,
    Bunch,
    Capsule,
    FruitRecord,
    Material,
    Sphere,
)
from pickpoint.data.writer import write_dataset
from pickpoint.errors import ConfigError
from pickpoint.rgbd import CameraRig, project


def _params(w: int = 320, h: int = 240) -> SynthParams:
    return SynthParams(width=w, height=h).replace(**LYCHEE_PARAMS)


@pytest.fixture(scope="module")
def frames() -> list:
    gen = LycheeGenerator(_params(), seed=2)
    return [gen.frame(i) for i in range(4)]


def test_same_seed_same_arrays() -> None:
    a, b = LycheeGenerator(_params(160, 120), 1), LycheeGenerator(_params(160, 120), 1)
    fa, fb = a.frame(2), b.frame(2)
    for x, y in ((fa.color, fb.color), (fa.depth_mm, fb.depth_mm), (fa.instances, fb.instances)):
        assert np.array_equal(x, y)
    assert not np.array_equal(fa.color, LycheeGenerator(_params(160, 120), 2).frame(2).color)


def test_fruit_boxes_are_tight_on_visible_pixels_and_inside_the_disc(frames: list) -> None:
    n_lab = 0
    for f in frames:
        t = lychee_targets(f)
        for ft, rec in zip(t.fruits, f.scene.fruits, strict=True):
            ys, xs = np.nonzero(f.instances == rec.inst)
            assert ft.visible_px == xs.size
            if ft.box is None:
                assert xs.size == 0
                continue
            assert ft.box == (xs.min(), ys.min(), xs.max() + 1.0, ys.max() + 1.0)
            # within the projected disc +-1 px (the disc's pixel box, corner-origin)
            uv = f.scene.project(rec.center[None])[0]
            rad = rec.radius * f.scene.fx / (rec.center[2] - rec.radius)
            rad *= 1 + ((uv[0] - f.scene.cx) ** 2 + (uv[1] - f.scene.cy) ** 2) / f.scene.fx**2
            x0, y0, x1, y1 = ft.box
            assert x0 >= uv[0] + 0.5 - rad - 1 and x1 <= uv[0] + 0.5 + rad + 1
            assert y0 >= uv[1] + 0.5 - rad - 1 and y1 <= uv[1] + 0.5 + rad + 1
            assert ft.visible_px <= ft.disc_px * 1.02 + 4
            want = (not f.scene.clusters[ft.cluster].background and ft.visible_px >= MIN_VISIBLE_PX
                    and ft.visible_fraction >= MIN_VISIBLE_FRACTION)  # fmt: skip
            assert ft.labelled == want
            n_lab += ft.labelled
        ann = lychee_annotation(f, t)
        assert [o.box for o in ann.objects] == [x.box for x in t.fruits if x.labelled]
    assert n_lab >= 8


def test_clusters_fruits_and_cut_points_agree(frames: list) -> None:
    for f in frames:
        t = lychee_targets(f)
        rig = CameraRig.from_intrinsics(f.intrinsics)
        ids = [i for c in t.clusters for i in c.fruit_ids]
        assert sorted(ids) == [x.id for x in t.fruits] == list(range(len(t.fruits)))
        for c in t.clusters:
            mine = [t.fruits[i] for i in c.fruit_ids]
            assert all(x.cluster == c.id for x in mine)
            lab = [x.box for x in mine if x.labelled]
            assert c.labelled_fruits == len(lab)
            if c.background:
                assert lab == [] and c.box is None
            if lab:
                b = np.array(lab)
                assert c.box == (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())
                assert c.cut_point_px[1] + 0.5 < c.box[1]  # the cut is above the cluster
            uv = project(np.array([c.cut_point_m]), rig.color)[0]
            assert np.abs(uv - np.array(c.cut_point_px)).max() < 0.5
            if c.cut_visible:
                u, v = (int(round(x)) for x in c.cut_point_px)
                assert f.scene.lookup_tables()["kind"][f.instances[v, u]] not in (LEAF, FRUIT)


def _hand_scene(leaf_over_fork: bool) -> LycheeScene:
    """Fork at (0, -0.06, 0.5); fruits: A alone, B hidden behind C (fruit occlusion), D behind
    a leaf (leaf occlusion); optionally a leaf right in front of the fork."""
    p = _params()
    s = LycheeScene.empty(p)
    s.look_seed = 3
    fork = np.array([0.0, -0.06, 0.5])
    bearing = np.stack([fork - [0, 0.08, 0], fork])
    sub = np.stack([fork, np.array([0.0, -0.02, 0.5])])
    wood = Material((0.15, 0.12, 0.06))
    ib, isb, ip = (s.add_instance(k, wood, row=0, bunch=0) for k in (PEDUNCLE, RACHIS, PEDICEL))
    s.capsules += [Capsule(ib, bearing[0], bearing[1], 0.0025),
                   Capsule(isb, sub[0], sub[1], 0.002)]  # fmt: skip
    cl = LycheeCluster(0, False, fork, bearing, [sub], ib, isb, ip)
    bunch = Bunch(0, 0, 0, bearing, fork, 0.08, peduncle_ids=[ib])
    centres = {"A": (0.0, 0.0, 0.5), "B": (0.09, 0.0, 0.5), "C": (0.095, 0.01, 0.45),
               "D": (-0.09, 0.0, 0.5)}  # fmt: skip
    for i, c in enumerate(centres.values()):
        inst = s.add_instance(FRUIT, Material((0.42, 0.03, 0.035)), row=0, bunch=0, fruit=i)
        s.spheres.append(Sphere(inst, np.array(c), 0.016))
        lf = LycheeFruit(i, 0, inst, np.array(c), 0.016, "red")
        cl.fruits.append(lf)
        s.fruits.append(lf)
        bunch.fruits.append(FruitRecord(inst, np.array(c), 0.016, "red"))
    s.clusters.append(cl)
    s.bunches.append(bunch)
    rng = np.random.default_rng(0)
    leaf = s.add_instance(LEAF, Material((0.03, 0.08, 0.02)))
    _leaflet(s, rng, leaf, np.array([-0.13, 0.012, 0.44]), np.array([1.0, 0.0, 0.0]),
             np.array([0.0, 0.0, -1.0]), 0.09)  # fmt: skip
    if leaf_over_fork:
        for y in (-0.075, -0.06, -0.045):  # three leaflets hide the fork and its branches
            _leaflet(s, rng, leaf, np.array([-0.04, y, 0.46]), np.array([1.0, 0.0, 0.0]),
                     np.array([0.0, 0.0, -1.0]), 0.08)  # fmt: skip
    return s


@pytest.mark.parametrize("leaf_over_fork", [False, True])
def test_occlusion_and_cut_visibility_on_a_hand_built_scene(leaf_over_fork: bool) -> None:
    gen = LycheeGenerator(_params(), 0)
    s = _hand_scene(leaf_over_fork)
    frame = gen.render_scene(s, np.random.default_rng(1), "hand")
    t = lychee_targets(frame)
    by = [x.occluded_by for x in t.fruits]
    assert by == ["none", "fruit", "none", "leaf"]
    assert t.fruits[0].visible_fraction > 0.97 and t.fruits[2].visible_fraction > 0.97
    assert t.occlusion == "both" and t.light == "normal"
    c = t.clusters[0]
    assert c.cut_visible is (not leaf_over_fork)
    assert c.branch_visible is (not leaf_over_fork)
    assert c.labelled_fruits == 4 and c.cut_point_px[1] < c.box[1]


def test_branch_mask_is_the_woody_instances(frames: list) -> None:
    for f in frames:
        kinds = f.scene.lookup_tables()["kind"][f.instances]
        m = branch_mask(f)
        assert m.dtype == np.uint8 and set(np.unique(m)) <= {0, 1}
        assert np.array_equal(m == 1, np.isin(kinds, WOODY_KINDS))
        assert m.any()


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("lychee") / "ds"
    rc = main(["synth", "--task", "lychee", "--out", str(out), "--n", "3", "--seed", "4",
               "--size", "320x240", "--split", "1:1:1", "--contact-sheet", "--quiet"])  # fmt: skip
    assert rc == 0
    return out


def test_dataset_layout_yaml_and_seg_yaml(dataset: Path) -> None:
    data = yaml.safe_load((dataset / "data.yaml").read_text())
    assert data == {"train": "images/train", "val": "images/val", "test": "images/test",
                    "channels": 3, "names": {0: "lychee"}, "encoding": "rgb",
                    "task": "detect"}  # fmt: skip
    assert (dataset / "seg.yaml").read_text() == SEG_YAML
    seg = yaml.safe_load(SEG_YAML)
    assert list(seg) == ["path", "train", "val", "test", "masks", "names", "ignore_index"]
    assert seg["names"] == {0: "background", 1: "branch"} and seg["ignore_index"] == 255
    for p in ("contact_sheet.png", "synth.yaml", "raw/rig.yaml"):
        assert (dataset / p).is_file()
    imgs = sorted(p.relative_to(dataset / "images") for p in (dataset / "images").rglob("*.png"))
    masks = sorted(p.relative_to(dataset / "masks") for p in (dataset / "masks").rglob("*.png"))
    assert imgs == masks and len(imgs) == 3
    meta = yaml.safe_load((dataset / "synth.yaml").read_text())
    st = meta["stats"]
    assert meta["task"] == "lychee" and st["frames"] == 3
    assert sum(st["light"].values()) == 3 and sum(st["occlusion"].values()) == 3
    assert meta["timing"]["frames_per_second"] > 0


def test_files_agree_with_raw_ground_truth(dataset: Path) -> None:
    n_boxes = 0
    for img in sorted((dataset / "images").rglob("*.png")):
        split, fid = img.parent.name, img.stem
        gt = json.loads((dataset / "raw" / f"{fid}.json").read_text())
        assert gt["task"] == "lychee" and gt["split"] == split
        ly = gt["lychee"]
        assert set(ly) == {"light", "occlusion", "fruits", "clusters"}
        assert set(ly["fruits"][0]) == {"id", "cluster", "labelled", "box", "center_px",
                                        "center_m", "radius_m", "visible_fraction",
                                        "occluded_by"}  # fmt: skip
        assert set(ly["clusters"][0]) == {"id", "fruit_ids", "labelled_fruits", "box",
                                          "cut_point_px", "cut_point_m", "cut_visible",
                                          "branch_visible"}  # fmt: skip
        # 3-channel image = the raw colour (RGB encoding written as BGR PNG)
        colour = cv2.imread(str(dataset / "raw" / f"{fid}_color.png"), cv2.IMREAD_UNCHANGED)
        x = cv2.imread(str(img), cv2.IMREAD_UNCHANGED)
        assert x.shape == (240, 320, 3) and np.array_equal(x, colour)
        # YOLO lines round-trip to the labelled fruits' boxes
        ann = read_labels(dataset / "labels" / split / f"{fid}.txt", 320, 240, DETECTION)
        want = [f["box"] for f in ly["fruits"] if f["labelled"]]
        got = [list(o.box) for o in ann.objects]
        assert len(got) == len(want) and all(o.cls == 0 for o in ann.objects)
        assert np.allclose(got, want, atol=2e-3) if want else got == []
        n_boxes += len(want)
        # branch mask = woody kinds of the instance PNG
        inst = cv2.imread(str(dataset / "raw" / f"{fid}_instances.png"), cv2.IMREAD_UNCHANGED)
        woody = np.isin(gt["instances"]["kind"], [KIND_NAMES[k] for k in WOODY_KINDS])
        mask = cv2.imread(str(dataset / "masks" / split / f"{fid}.png"), cv2.IMREAD_UNCHANGED)
        assert mask.dtype == np.uint8 and np.array_equal(mask, woody[inst].astype(np.uint8))
    assert n_boxes > 0


def _hashes(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "synth.yaml"}  # fmt: skip


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    kw = dict(n=2, seed=9, params=_params(160, 120), progress=False, task="lychee")
    write_dataset(tmp_path / "a", **kw)
    write_dataset(tmp_path / "b", **kw)
    assert _hashes(tmp_path / "a") == _hashes(tmp_path / "b")
    ya, yb = (yaml.safe_load((tmp_path / d / "synth.yaml").read_text()) for d in "ab")
    ya.pop("timing"), yb.pop("timing")
    assert ya == yb


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"task": "lychees"}, "--task must be one of"),
     ({"task": "lychee", "augment": "x7"}, "--augment x7 is not supported for --task lychee"),
     ({"task": "lychee", "augment": "x5"}, "use --augment none"),
     ({"task": "lychee", "coco": True}, "do not apply to --task lychee")],
)  # fmt: skip
def test_refused_options(tmp_path: Path, kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        write_dataset(tmp_path / "x", 1, params=_params(160, 120), progress=False, **kwargs)
    assert not (tmp_path / "x").exists()


def test_cli_refuses_augment_with_lychee(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = main(["synth", "--task", "lychee", "--augment", "x7", "--out", str(tmp_path / "o"),
               "--n", "1", "--size", "160x120", "--quiet"])  # fmt: skip
    assert rc == 2 and "not supported for --task lychee" in capsys.readouterr().err


def test_overwrite_removes_stale_masks(tmp_path: Path) -> None:
    kw = dict(seed=1, params=_params(160, 120), progress=False, task="lychee")
    write_dataset(tmp_path / "d", 3, **kw)
    write_dataset(tmp_path / "d", 1, overwrite=True, **kw)
    assert len(list((tmp_path / "d" / "masks").rglob("*.png"))) == 1


def test_synth_help_imports_no_torch() -> None:
    import subprocess
    import sys

    code = ("import sys\nfrom pickpoint.cli import main\ntry:\n    main(['synth', '--help'])\n"
            "except SystemExit:\n    pass\nassert 'torch' not in sys.modules, 'torch imported'\n"
            "import pickpoint.data.lychee_writer\nassert 'torch' not in sys.modules\n")  # fmt: skip
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "lychee" in r.stdout
