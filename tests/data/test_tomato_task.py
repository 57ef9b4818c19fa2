"""``pickpoint synth --task tomato``: seed 001's four classes and four keypoints, exactly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pickpoint.cli import main
from pickpoint.data.augment import Sample, hflip
from pickpoint.data.check import check_dataset
from pickpoint.data.formats.yolo_pose import read_labels
from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.data.synth.scene import (
    CALYX,
    FRUIT,
    LEAF,
    PEDICEL,
    Bunch,
    Capsule,
    FruitRecord,
    Leaflet,
    Material,
    Scene,
    Sphere,
)
from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, TomatoRecord, generate_tomato_scene
from pickpoint.data.tomato_task import (
    CLASS_KEYPOINTS,
    FLIP_IDX,
    IMMATURE,
    STEM,
    TOMATO,
    TOMATO_STEM,
    target_objects,
    tomato_annotation,
    tomato_targets,
)

W, H = 640, 480
F = 0.96 * W  # SynthParams' focal length


def _params() -> SynthParams:
    return SynthParams(width=W, height=H).replace(**TOMATO_PARAMS)


def _one_tomato_scene(stage: str = "ripe", leaf_over_pedicel: bool = False) -> Scene:
    """A tomato of radius 3 cm on the optical axis at 0.5 m, upright (axis +y), its pedicel
    going straight up from the calyx, knuckle 1.5 cm above the top."""
    params = _params()
    scene = Scene.empty(params)
    c, r = np.array([0.0, 0.0, 0.5]), 0.03
    axis = np.array([0.0, 1.0, 0.0])
    top, bottom = c - axis * r, c + axis * r
    knuckle = top - axis * 0.015
    base = top - axis * 0.03
    ip = scene.add_instance(PEDICEL, Material((0.2, 0.3, 0.07)), row=0, bunch=0)
    ic = scene.add_instance(CALYX, Material((0.07, 0.2, 0.03)), row=0, bunch=0)
    albedo = (0.5, 0.05, 0.045) if stage == "ripe" else (0.2, 0.34, 0.06)
    i_f = scene.add_instance(FRUIT, Material(albedo, 0.0), row=0, bunch=0, fruit=0)
    scene.capsules.append(Capsule(ip, base, top, 0.0025))
    scene.spheres.append(Sphere(ip, knuckle, 0.0035))
    scene.spheres.append(Sphere(ic, c - axis * r * 0.93, r * 0.22))
    scene.spheres.append(Sphere(i_f, c, r))
    ripeness = "red" if stage == "ripe" else "green"
    scene.bunches.append(Bunch(0, 0, 0, np.stack([base, knuckle]), knuckle, 0.0,
                               fruits=[FruitRecord(i_f, c, r, ripeness)]))  # fmt: skip
    scene.tomatoes.append(
        TomatoRecord(
            0,
            0,
            0,
            stage,
            c,
            r,
            axis,
            np.stack([knuckle, top, c, bottom]),
            np.stack([base, knuckle, top]),
            i_f,
            ic,
            ip,
        )  # fmt: skip
    )
    if leaf_over_pedicel:  # a leaf blade 5 cm in front of the knuckle, 4 cm wide
        il = scene.add_instance(LEAF, Material((0.06, 0.17, 0.03)))
        origin = knuckle + np.array([-0.02, 0.0, -0.05])
        scene.leaflets.append(
            Leaflet(il, origin, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.04, 0.008)
        )
    scene.background_depth_m = 2.0
    return scene


def _frame(scene: Scene):
    return SceneGenerator(_params(), 0).render_scene(scene, np.random.default_rng(0), "hand")


def test_an_upright_tomato_on_the_axis_gets_its_known_boxes_and_keypoints():
    frame = _frame(_one_tomato_scene())
    (t,) = tomato_targets(frame, _params())
    assert t.labelled and t.pickable and t.reason == ""
    assert t.visibility.tolist() == [2, 2, 2, 2]
    # p3 (centre on the optical axis) lands on the principal point: corner-origin (320, 240)
    xy = t.uv + 0.5
    assert xy[2].tolist() == pytest.approx([320.0, 240.0], abs=1e-9)
    # p2 / p4 at the poles: 614.4 * 0.03 / 0.5 = 36.86 px above / below the centre
    r_px = F * 0.03 / 0.5
    assert xy[1].tolist() == pytest.approx([320.0, 240.0 - r_px], abs=1e-6)
    assert xy[3].tolist() == pytest.approx([320.0, 240.0 + r_px], abs=1e-6)
    # the knuckle 1.5 cm above the top: at 0.5 m depth -> 614.4 * 0.045 / 0.5 px above centre
    assert xy[0].tolist() == pytest.approx([320.0, 240.0 - F * 0.045 / 0.5], abs=1e-6)
    # tomato box: the disc, +-36.9 px around (320, 240) (sub-pixel: the pixels it covers)
    x0, y0, x1, y1 = t.tomato_box
    assert abs(x0 - (320 - r_px)) <= 1 and abs(x1 - (320 + r_px)) <= 1
    assert abs(y1 - (240 + r_px)) <= 1.01 and y0 <= 240 - r_px + 1
    # the stem box is the pedicel above the fruit: 3 cm long -> from about 55 px above centre
    sx0, sy0, sx1, sy1 = t.stem_box
    assert sy0 == pytest.approx(240 - F * 0.06 / 0.5 - F * 0.0025 / 0.5, abs=1.5)
    assert sx1 - sx0 == pytest.approx(2 * F * 0.0035 / 0.5, abs=2)  # knuckle diameter
    assert t.combined_box == (min(x0, sx0), sy0, max(x1, sx1), y1)


def test_each_class_carries_only_its_own_keypoints():
    frame = _frame(_one_tomato_scene())
    (t,) = tomato_targets(frame, _params())
    rows = target_objects(t)
    assert [o.cls for o in rows] == [TOMATO_STEM, STEM, TOMATO]
    for o in rows:
        labelled = np.flatnonzero(o.keypoints[:, 2] > 0).tolist()
        assert labelled == list(CLASS_KEYPOINTS[o.cls])
        for x, y, v in o.keypoints[o.keypoints[:, 2] > 0]:
            assert v == 2
            assert o.box[0] <= x <= o.box[2] and o.box[1] <= y <= o.box[3]  # seed 001 §2.2
    assert rows[0].keypoints[:, :2] == pytest.approx(t.uv + 0.5)


def test_an_immature_tomato_is_a_box_without_keypoints():
    frame = _frame(_one_tomato_scene(stage="green"))
    (t,) = tomato_targets(frame, _params())
    rows = target_objects(t)
    assert [o.cls for o in rows] == [IMMATURE]
    assert not rows[0].keypoints.any() and rows[0].box == t.tomato_box


def test_a_leaf_over_the_pedicel_makes_p1_pi_no():
    frame = _frame(_one_tomato_scene(leaf_over_pedicel=True))
    (t,) = tomato_targets(frame, _params())
    assert t.visibility.tolist() == [1, 2, 2, 2]
    assert t.stem_box is None  # under half of the pedicel visible: no stem box
    default = target_objects(t)  # hidden points unlabelled (0 0 0) ...
    assert [o.cls for o in default] == [TOMATO_STEM, TOMATO]
    assert default[0].keypoints[0].tolist() == [0.0, 0.0, 0.0]
    # ... or, with occluded_visibility=1, kept with v = 1 when inside the box (pi_NO)
    kept = target_objects(t, occluded_visibility=1)[0].keypoints[0]
    box = t.combined_box
    inside = box[0] <= kept[0] <= box[2] and box[1] <= kept[1] <= box[3]
    assert kept[2] == (1.0 if inside else 0.0)


def test_generated_scene_keypoints_follow_the_fruit_geometry():
    params = _params()
    scene = generate_tomato_scene(params, np.random.default_rng([0, 0]))
    assert scene.tomatoes
    for r in scene.tomatoes:
        p1, p2, p3, p4 = r.keypoints_xyz
        assert np.linalg.norm(r.axis) == pytest.approx(1.0)
        assert p2 == pytest.approx(r.center - r.axis * r.radius)
        assert p4 == pytest.approx(r.center + r.axis * r.radius)
        assert p3 == pytest.approx(r.center)
        assert 0.025 * 0.88 <= r.radius <= 0.042 * 1.12
        # p1 lies on the pedicel between its rachis end and its calyx end, outside the fruit
        base, knuckle, tip = r.pedicel
        assert p1 == pytest.approx(knuckle)
        assert np.linalg.norm(p1 - r.center) > r.radius
        assert r.axis[1] > 0  # fruit hang downwards (y down)


def test_frame_labels_project_the_3d_keypoints_and_stay_in_their_boxes():
    params = _params()
    frame = SceneGenerator(params, seed=5, scene_builder=generate_tomato_scene).frame(1)
    targets = tomato_targets(frame, params)
    ann = tomato_annotation(frame, params)
    assert ann.objects, "seed 5 frame 1 has labelled tomatoes"
    counts = {c: sum(o.cls == c for o in ann.objects) for c in range(4)}
    pick = [t for t in targets if t.labelled and t.pickable]
    assert counts[TOMATO] == counts[TOMATO_STEM] == len(pick)
    assert counts[STEM] == sum(t.stem_box is not None for t in pick)
    assert counts[IMMATURE] == sum(t.labelled and not t.pickable for t in targets)
    for t in pick:
        proj = frame.scene.project(t.record.keypoints_xyz) + 0.5
        rows = target_objects(t)
        for k in range(4):
            if rows[0].keypoints[k, 2] == 2:
                assert rows[0].keypoints[k, :2] == pytest.approx(proj[k])
    for o in ann.objects:
        for x, y, _v in o.keypoints[o.keypoints[:, 2] > 0]:
            assert o.box[0] <= x <= o.box[2] and o.box[1] <= y <= o.box[3]
    for t in targets:
        assert t.labelled or t.reason


def test_flip_idx_keeps_keypoint_meaning_on_a_flipped_frame():
    frame = _frame(_one_tomato_scene())
    params = _params()
    ann = tomato_annotation(frame, params)
    s = Sample(frame.color, frame.depth_mm, ann)
    flipped = hflip(s, FLIP_IDX)
    # render the mirrored scene: x -> -x; its labels equal the flipped labels
    mirrored = _one_tomato_scene()
    for sp in mirrored.spheres:
        sp.center = sp.center * [-1, 1, 1]
    for cp in mirrored.capsules:
        cp.a, cp.b = cp.a * [-1, 1, 1], cp.b * [-1, 1, 1]
    for r in mirrored.tomatoes:
        r.keypoints_xyz = r.keypoints_xyz * [-1, 1, 1]
    # the principal point sits at (W - 1) / 2, so mirroring about x = 0 is exactly x -> W - x
    ann_m = tomato_annotation(_frame(mirrored), params)
    for a, b in zip(flipped.ann.objects, ann_m.objects, strict=True):
        assert a.cls == b.cls
        assert a.keypoints == pytest.approx(b.keypoints, abs=1e-9)
        assert a.box == pytest.approx(b.box, abs=1.0)


@pytest.fixture(scope="module")
def tomato_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tomato") / "ds"
    rc = main(["synth", "--task", "tomato", "--out", str(out), "--n", "3", "--seed", "2",
               "--quiet", "--labelme", "--occluded-visibility", "1",
               "--contact-sheet"])  # fmt: skip
    assert rc == 0
    return out


def test_dataset_layout_is_a_four_keypoint_pose_set(tomato_set: Path):
    data = yaml.safe_load((tomato_set / "data.yaml").read_text())
    assert data["names"] == {0: "tomato_stem", 1: "stem", 2: "tomato", 3: "immature"}
    assert data["kpt_shape"] == [4, 3] and data["flip_idx"] == [0, 1, 2, 3]
    assert data["channels"] == 3 and data["encoding"] == "rgb" and data["task"] == "pose"
    assert data["kpt_names"][2] == ["pedicel", "calyx", "centre", "bottom"]
    assert check_dataset(tomato_set) == []
    assert (tomato_set / "contact_sheet.png").is_file()
    gt = json.loads(next((tomato_set / "raw").glob("*.json")).read_text())
    assert gt["task"] == "tomato" and gt["tomato_classes"][3] == "immature"
    e = next(e for e in gt["tomatoes"] if e["labelled"] and e["pickable"])
    assert len(e["keypoints_xyz_m"]) == 4 and len(e["visibility"]) == 4
    assert e["boxes"]["tomato"] is not None and e["boxes"]["immature"] is None
    assert e["mask_rle"]["size"] == [480, 640]


def test_labelme_with_pi_no_round_trips_to_the_same_labels(tomato_set: Path, tmp_path: Path):
    lm_dir = tomato_set / "labelme" / "train"
    doc = json.loads(next(lm_dir.glob("*.json")).read_text())
    labels = {s["label"] for s in doc["shapes"]}
    assert labels <= {"tomato_stem", "stem", "tomato", "immature", "p1", "p2", "p3", "p4",
                      "p1_NO", "p2_NO", "p3_NO", "p4_NO"}  # fmt: skip
    out = tmp_path / "back"
    rc = main(["convert", str(lm_dir), "--from", "labelme", "--to", "yolo", "--out", str(out),
               "--names", "tomato_stem,stem,tomato,immature", "--kpt-names", "p1,p2,p3,p4",
               "--images", str(tomato_set / "raw")])  # fmt: skip
    assert rc == 0
    converted = sorted((out / "labels" / "train").glob("*.txt"))
    assert len(converted) == len(list(lm_dir.glob("*.json"))) > 0
    for src in converted:
        orig = tomato_set / "labels" / "train" / src.name.replace("_color", "")
        a, b = (read_labels(f, W, H, (4, 3)).objects for f in (src, orig))
        assert [o.cls for o in a] == [o.cls for o in b]
        for oa, ob in zip(a, b, strict=True):
            assert oa.keypoints == pytest.approx(ob.keypoints, abs=2e-6)


def test_x7_augmentation_keeps_the_ripeness_classes(tmp_path: Path):
    out = tmp_path / "x7"
    rc = main(["synth", "--task", "tomato", "--out", str(out), "--n", "1", "--seed", "2",
               "--quiet", "--augment", "x7", "--split", "1:0:0"])  # fmt: skip
    assert rc == 0
    files = sorted((out / "labels" / "train").glob("*.txt"))
    assert len(files) == 7
    classes = [sorted(int(line.split()[0]) for line in f.read_text().splitlines()) for f in files]
    orig = classes[[f.stem for f in files].index("synth_s2_000000")]
    for c in classes:  # no relabelling by keypoint visibility (seed 000's rule) for seed 001
        assert set(c) <= set(orig)


def _labelme_doc(shapes: list[dict]) -> dict:
    return {"shapes": shapes, "imageWidth": 640, "imageHeight": 480, "imagePath": "t.png"}


def _rect(label: str, box: list[float], gid) -> dict:
    return {"label": label, "points": [box[:2], box[2:]], "group_id": gid,
            "shape_type": "rectangle"}  # fmt: skip


def _pt(label: str, xy: list[float], gid=None) -> dict:
    return {"label": label, "points": [xy], "group_id": gid, "shape_type": "point"}


NAMES4 = ("tomato_stem", "stem", "tomato", "immature")
LM_KPTS = ("p1", "p2", "p3", "p4")


def test_labelme_points_without_group_go_to_the_smallest_box_that_holds_them():
    from pickpoint.data.formats.labelme import from_labelme

    doc = _labelme_doc([
        _rect("tomato_stem", [100, 40, 200, 200], 0), _rect("tomato", [100, 80, 200, 200], 1),
        _pt("p1", [150, 60]),  # only in the combined box
        _pt("p2_NO", [150, 85]), _pt("p3", [150, 140]),  # in both: the tomato box is smaller
    ])  # fmt: skip
    ann = from_labelme(doc, NAMES4, LM_KPTS, "t.json")
    comb, tom = ann.objects
    assert comb.keypoints.tolist() == [[150, 60, 2], [0, 0, 0], [0, 0, 0], [0, 0, 0]]
    assert tom.keypoints.tolist() == [[0, 0, 0], [150, 85, 1], [150, 140, 2], [0, 0, 0]]


def test_labelme_with_more_than_four_points_in_a_group_is_refused():
    from pickpoint.data.formats.labelme import from_labelme
    from pickpoint.errors import FileFormatError

    shapes = [_rect("tomato_stem", [100, 40, 200, 200], 0)]
    shapes += [_pt(k, [150, 50 + 10 * i], 0) for i, k in enumerate(LM_KPTS)]
    with pytest.raises(FileFormatError, match=r"t.json: shapes\[5\]: keypoint 'p2' given twice "
                       r"for the object of group 0"):  # fmt: skip
        from_labelme(_labelme_doc([*shapes, _pt("p2", [160, 90], 0)]), NAMES4, LM_KPTS, "t.json")
    with pytest.raises(FileFormatError, match=r"shapes\[5\]: point label 'p5' is not a keypoint "
                       r"name or <name>_NO \(keypoints \['p1', 'p2', 'p3', 'p4'\]\)"):  # fmt: skip
        from_labelme(_labelme_doc([*shapes, _pt("p5", [160, 90], 0)]), NAMES4, LM_KPTS, "t.json")
    with pytest.raises(FileFormatError, match=r"shapes\[1\]: point \(10.0, 10.0\) has no "
                       r"group_id and lies in no rectangle"):  # fmt: skip
        from_labelme(_labelme_doc([shapes[0], _pt("p1", [10, 10])]), NAMES4, LM_KPTS, "t.json")
