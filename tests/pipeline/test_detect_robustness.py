"""``pickpoint detect`` on careless or hostile input: bad frames are skipped and counted, Ctrl-C
stops after the current frame, colliding stems and unphysical hand-eye files are refused, and a
run without a rig says once that there is no 3D (docs/trust.md)."""

import json
import signal

import cv2
import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.errors import CalibrationError, FileFormatError, PickpointError
from pickpoint.pipeline import HarvestPerception, HarvestResult
from pickpoint.pipeline import commands as detect_commands
from pickpoint.pipeline.perception import NoRigWarning
from pickpoint.pipeline.sources import discover
from pickpoint.rgbd import RGBDFrame, fuse_rgbd, write_rgbd_png
from tests.pipeline.conftest import write_pairs


def _detect(source, ckpt, out, *extra):
    return main(
        [
            "detect",
            str(source),
            "--model",
            str(ckpt),
            "--out",
            str(out),
            "--imgsz",
            "160",
            "--conf",
            "0.001",
            *map(str, extra),
        ]
    )


def _jsonl_ids(out):
    lines = (out / "results.jsonl").read_text().splitlines()
    return [json.loads(x)["frame_id"] for x in lines]  # every line is complete JSON


# ---- one bad frame never stops a folder ---------------------------------------------------------
def test_every_kind_of_bad_frame_is_skipped_counted_and_named(
    tmp_path, toy_rgbd, untrained_ckpt, capsys
):
    d = write_pairs(tmp_path / "frames", ["a", "c"], toy_rgbd)
    cv2.imwrite(str(d / "b_color.png"), toy_rgbd[0][..., ::-1])  # colour without its depth
    (d / "d_color.png").write_bytes(b"not a png")  # unreadable
    (d / "d_depth.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    assert _detect(d, untrained_ckpt, out) == 1
    cap = capsys.readouterr()
    assert (
        f"skipped {d / 'b_color.png'}: no depth file for this frame; model untrained takes "
        "RGB-D input (4 channels)" in cap.err
    )
    assert f"skipped {d / 'd_color.png'}: not a readable image" in cap.err
    assert "2 frame(s) failed:" in cap.err and "Traceback" not in cap.err
    assert "2 frames, " in cap.out and ", 2 failed; results in" in cap.out
    assert _jsonl_ids(out) == ["a", "c"]  # later frames were processed
    assert sorted(p.name for p in out.glob("*.json")) == ["a.json", "c.json"]


def test_a_four_channel_png_refused_by_the_reader_is_one_failed_frame(
    tmp_path, toy_rgbd, untrained_ckpt, capsys, monkeypatch
):
    # The rgbd reader refuses a PNG whose alpha is not a depth code (e.g. constant 255); what
    # this test pins is that detect turns such a refusal into one skipped, counted frame.
    import pickpoint.rgbd

    color, depth, _ = toy_rgbd
    d = tmp_path / "pngs"
    d.mkdir()
    write_rgbd_png(d / "good.png", fuse_rgbd(RGBDFrame(color, depth)))
    cv2.imwrite(
        str(d / "plain.png"), np.dstack([color[..., ::-1], np.full(color.shape[:2], 255, np.uint8)])
    )
    real = pickpoint.rgbd.read_rgbd_png

    def reader(path):
        if "plain" in str(path):
            raise FileFormatError(f"{path}: alpha channel is constant (255), not a depth code")
        return real(path)

    monkeypatch.setattr(pickpoint.rgbd, "read_rgbd_png", reader)
    out = tmp_path / "out"
    assert _detect(d, untrained_ckpt, out) == 1
    err = capsys.readouterr().err
    assert f"skipped {d / 'plain.png'}: alpha channel is constant (255), not a depth code" in err
    assert _jsonl_ids(out) == ["good"]


def test_out_that_is_a_file_is_one_line(tmp_path, toy_rgbd, untrained_ckpt, capsys):
    d = write_pairs(tmp_path / "frames", ["a"], toy_rgbd)
    (tmp_path / "taken").write_text("x")
    assert _detect(d, untrained_ckpt, tmp_path / "taken") == 2
    err = capsys.readouterr().err
    assert (
        err == f"pickpoint detect: error: --out {tmp_path / 'taken'} exists and is not a folder\n"
    )


# ---- Ctrl-C -------------------------------------------------------------------------------------
def _interrupt_at(monkeypatch, k, how):
    """Make the k-th perception call (0-based) see a Ctrl-C: a real SIGINT, or a bare
    KeyboardInterrupt (what a second Ctrl-C or a foreign thread gives)."""
    real = HarvestPerception.__call__
    calls = []

    def call(self, frame, frame_id=None):
        calls.append(frame_id)
        if len(calls) == k + 1:
            if how == "signal":
                signal.raise_signal(signal.SIGINT)
            else:
                raise KeyboardInterrupt
        return real(self, frame, frame_id)

    monkeypatch.setattr(HarvestPerception, "__call__", call)
    return calls


def test_ctrl_c_finishes_the_current_frame_prints_the_summary_and_exits_130(
    tmp_path, toy_rgbd, untrained_ckpt, capsys, monkeypatch
):
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    d = write_pairs(tmp_path / "frames", ["a", "b", "c", "d"], toy_rgbd)
    calls = _interrupt_at(monkeypatch, 1, "signal")
    out = tmp_path / "out"
    assert _detect(d, untrained_ckpt, out) == 130
    cap = capsys.readouterr()
    assert calls == ["a", "b"]  # frame b, in progress at the Ctrl-C, was finished; c never began
    assert _jsonl_ids(out) == ["a", "b"] and (out / "b.json").is_file()
    assert "2 frames, " in cap.out and "stopped after 2 of 4 frames" in cap.out
    assert cap.err.strip().splitlines()[-1] == (
        "pickpoint detect: interrupted: stopped after 2 of 4 frame(s); results.jsonl holds the "
        "2 completed one(s)"
    )
    assert "Traceback" not in cap.err
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored


def test_a_hard_interrupt_drops_only_the_frame_in_progress(
    tmp_path, toy_rgbd, untrained_ckpt, capsys, monkeypatch
):
    d = write_pairs(tmp_path / "frames", ["a", "b", "c"], toy_rgbd)
    _interrupt_at(monkeypatch, 1, "raise")
    out = tmp_path / "out"
    assert _detect(d, untrained_ckpt, out) == 130
    cap = capsys.readouterr()
    assert _jsonl_ids(out) == ["a"] and not (out / "b.json").exists()
    assert "1 frames, " in cap.out and "stopped after 1 of 3 frames" in cap.out
    assert "pickpoint detect: interrupted: stopped after 1 of 3 frame(s)" in cap.err


def test_run_detect_api_raises_detect_interrupted_with_partial_results(
    tmp_path, toy_rgbd, untrained_ckpt, monkeypatch
):
    d = write_pairs(tmp_path / "frames", ["a", "b", "c"], toy_rgbd)
    _interrupt_at(monkeypatch, 0, "signal")
    with pytest.raises(detect_commands.DetectInterrupted) as info:
        detect_commands.run_detect(d, tmp_path / "out", model=str(untrained_ckpt), quiet=True)
    assert [r.frame_id for r in info.value.results] == ["a"] and info.value.total == 3
    assert isinstance(info.value, KeyboardInterrupt)


# ---- same-stem collisions -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "files, first, second",
    [
        (["f0_color.png", "f0_color.jpg", "f0_depth.png"], "f0_color.jpg", "f0_color.png"),
        (["color/f0.png", "color/f0.jpg", "depth/f0.png"], "color/f0.jpg", "color/f0.png"),
        (["f0_color.png", "f0_depth.png", "f0_depth.npy"], "f0_depth.npy", "f0_depth.png"),
        (["color/f0.png", "depth/f0.png", "depth/f0.tif"], "depth/f0.png", "depth/f0.tif"),
    ],
)
def test_two_files_of_one_stem_are_an_error_naming_both(tmp_path, files, first, second):
    for name in files:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"")
    with pytest.raises(FileFormatError) as info:
        discover(tmp_path)
    msg = str(info.value)
    assert f"frame 'f0': {tmp_path / first} and {tmp_path / second}" in msg


def test_collision_via_the_cli_is_refused_before_any_output(
    tmp_path, toy_rgbd, untrained_ckpt, capsys
):
    d = write_pairs(tmp_path / "frames", ["f0"], toy_rgbd)
    cv2.imwrite(str(d / "f0_color.jpg"), toy_rgbd[0][..., ::-1])
    assert _detect(d, untrained_ckpt, tmp_path / "out") == 2
    err = capsys.readouterr().err
    assert err == (
        f"pickpoint detect: error: two colour files for frame 'f0': {d / 'f0_color.jpg'} and "
        f"{d / 'f0_color.png'}; keep one (each frame needs a unique stem)\n"
    )
    assert not (tmp_path / "out").exists()


def test_distinct_stems_pair_with_their_own_depth(tmp_path):
    for name in (
        "a_color.png",
        "a_depth.npy",
        "b_color.jpg",
        "b_depth.PNG",
        "color_only_color.png",
    ):
        (tmp_path / name).write_bytes(b"")
    specs, rig = discover(tmp_path)
    got = [(s.frame_id, s.color.name, s.depth and s.depth.name) for s in specs]
    assert got == [
        ("a", "a_color.png", "a_depth.npy"),
        ("b", "b_color.jpg", "b_depth.PNG"),
        ("color_only", "color_only_color.png", None),
    ]
    assert rig is None


# ---- hand-eye transform -------------------------------------------------------------------------
def _defects():
    scaled = np.diag([2.0, 3.0, 1.0, 1.0])
    mirrored = np.diag([-1.0, 1.0, 1.0, 1.0])
    nan = np.eye(4)
    nan[0, 3] = np.nan
    inf = np.eye(4)
    inf[1, 3] = -np.inf
    mm = np.eye(4)
    mm[:3, 3] = [500.0, 0.0, 0.0]
    return {
        "scaled": (scaled, "rotation block is not orthonormal"),
        "mirrored": (mirrored, "determinant -1.0000, expected +1"),
        "nan": (nan, "contains NaN or inf"),
        "inf": (inf, "contains NaN or inf"),
        "millimetres": (
            mm,
            "translation is 500.000 m, more than 5 m: millimetres given where metres are expected?",
        ),
    }


@pytest.mark.parametrize("case", sorted(_defects()))
def test_unphysical_T_base_camera_is_refused_by_the_api(untrained, rig, case):
    T, expected = _defects()[case]
    with pytest.raises(CalibrationError) as info:
        HarvestPerception(untrained, rig, T)
    assert str(info.value).startswith("T_base_camera ") and expected in str(info.value)


@pytest.mark.parametrize("case", sorted(_defects()))
def test_unphysical_hand_eye_file_is_refused_by_detect(
    tmp_path, toy_rgbd, untrained_ckpt, capsys, case
):
    T, expected = _defects()[case]
    d = write_pairs(tmp_path / "frames", ["a"], toy_rgbd)
    text = json.dumps({"T_base_camera": T.tolist()})  # NaN/inf as JSON's NaN/Infinity tokens
    (tmp_path / "he.json").write_text(text)
    assert _detect(d, untrained_ckpt, tmp_path / "out", "--hand-eye", tmp_path / "he.json") == 2
    err = capsys.readouterr().err
    assert err.startswith(f"pickpoint detect: error: {tmp_path / 'he.json'}: T_base_camera ")
    assert expected in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_a_rigid_hand_eye_is_accepted_unchanged(untrained, rig):
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[:3, 3] = [0.1, 0.0, 1.2]
    p = HarvestPerception(untrained, rig, T)
    np.testing.assert_array_equal(p.T_base_camera, T)
    assert p.T_base_camera.dtype == np.float64


def test_load_hand_eye_is_still_importable_from_pipeline_commands(tmp_path):
    (tmp_path / "he.yaml").write_text(f"T_base_camera: {np.diag([2.0, 3.0, 1.0, 1.0]).tolist()}\n")
    with pytest.raises(CalibrationError, match="he.yaml: T_base_camera rotation block"):
        detect_commands.load_hand_eye(tmp_path / "he.yaml")


# ---- no rig, no 3D: said once -------------------------------------------------------------------
def test_no_rig_is_said_once_per_instance(untrained, rig, recwarn):
    from tests.pipeline.conftest import fake_results

    p = HarvestPerception(untrained)
    pred = fake_results([[100, 50, 160, 120, 0.9, 0]], [[[130, 60, 0.9]]])
    depth = np.full((480, 640), 600, np.uint16)
    for _ in range(3):
        res = p.postprocess(pred, depth, None, 640, 480)
    assert res.depth_m[0] == pytest.approx(0.6) and np.isnan(res.xyz_camera[0]).all()
    assert res.order.tolist() == [-1]
    warned = [w for w in recwarn if issubclass(w.category, NoRigWarning)]
    assert len(warned) == 1
    assert "no camera rig" in str(warned[0].message) and "no 3D" in str(warned[0].message)
    rigged = HarvestPerception(untrained, rig)
    assert np.isfinite(rigged.postprocess(pred, depth, rig, 640, 480).xyz_camera).all()
    assert len([w for w in recwarn if issubclass(w.category, NoRigWarning)]) == 1


def test_detect_without_a_rig_says_so_once_on_stderr(tmp_path, toy_rgbd, untrained_ckpt, capsys):
    d = write_pairs(tmp_path / "frames", ["a", "b", "c"], toy_rgbd, rig=False)
    assert _detect(d, untrained_ckpt, tmp_path / "out") == 0
    err = capsys.readouterr().err
    assert err.count("pickpoint detect: warning: no camera rig (intrinsics) given") == 1
    assert "no 3D picking points" in err and "--rig RIG.yaml" in err


def test_detect_with_a_rig_says_nothing_about_rigs(tmp_path, toy_rgbd, untrained_ckpt, capsys):
    d = write_pairs(tmp_path / "frames", ["a"], toy_rgbd)
    assert _detect(d, untrained_ckpt, tmp_path / "out") == 0
    assert "rig" not in capsys.readouterr().err


# ---- results are strict JSON --------------------------------------------------------------------
def test_results_never_contain_nan_or_infinity_tokens(tmp_path):
    inf, nan = np.inf, np.nan
    r = HarvestResult.from_single_point(
        class_id=[0],
        confidence=[nan],
        xyxy=[[1, 2, inf, 4]],
        pick_xy=[[inf, 3]],
        pick_confidence=[inf],
        depth_m=[-inf],
        xyz_camera=[[inf, nan, 1.0]],
        xyz_base=[[-inf, 0.0, 0.0]],
        distance_m=[inf],
        order=[-1],
        names={0: "pickable"},
        timings_ms={"model": inf},
    )
    text = r.to_json(tmp_path / "r.json")

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    doc = json.loads(text, parse_constant=refuse)
    t = doc["targets"][0]
    assert t["confidence"] is None and t["xyxy"] == [1.0, 2.0, None, 4.0]
    assert t["distance_m"] is None
    assert t["points"]["cut"] == {
        "xy": [None, 3.0],
        "confidence": None,
        "depth_m": None,
        "xyz_camera": [None, None, 1.0],
        "xyz_base": [None, 0.0, 0.0],
    }
    assert doc["timings_ms"] == {"model": None}
    back = HarvestResult.from_json(tmp_path / "r.json")
    assert back.to_dict() == doc


def test_detect_errors_are_pickpoint_errors_for_api_callers(tmp_path):
    with pytest.raises(PickpointError, match="source not found"):
        detect_commands.run_detect(tmp_path / "missing", tmp_path / "out")
