"""``pickpoint detect`` on ROS recordings: the same results as the PNG-folder path on the same
frames, rig from CameraInfo, hand-eye from tf, and the failures a recording brings (truncated,
a topic that is not there, depth without CameraInfo, Ctrl-C); ``pickpoint bag-info``."""

import json
import shutil
import signal

import numpy as np
import pytest

from pickpoint.cli import main
from pickpoint.errors import CalibrationError
from pickpoint.pipeline import HarvestPerception, HarvestResult, PerceptionConfig
from pickpoint.pipeline.commands import run_detect
from pickpoint.rgbd import CameraRig, RGBDFrame
from tests.rgbd import bagwriter as bw

T0 = 1_700_000_000 * 10**9
DT = 33_333_333


@pytest.fixture(scope="module")
def frames(toy_rgbd):
    color, depth, intr = toy_rgbd
    rng = np.random.default_rng(5)
    out = []
    for i in range(4):
        c = np.clip(color.astype(int) + rng.integers(-30, 30, color.shape), 0, 255)
        out.append((c.astype(np.uint8), np.where(depth > 0, depth + 11 * i, 0).astype(np.uint16)))
    return out, intr


def _recording(frames, **kw):
    fr, intr = frames
    st = [T0 + i * DT for i in range(len(fr))]
    kw.setdefault("info", intr)
    return bw.Recording([c for c, _ in fr], st, [d for _, d in fr], [s + 3_000_000 for s in st],
                        **kw)  # fmt: skip


def _detect(source, ckpt, out, *extra):
    return main(["detect", str(source), "--model", str(ckpt), "--out", str(out), "--imgsz", "160",
                 "--conf", "0.001", *map(str, extra)])  # fmt: skip


def _docs(out):
    lines = (out / "results.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines]


def _comparable(doc):
    return {k: v for k, v in doc.items() if k not in ("frame_id", "timings_ms")}


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_detection_on_a_bag_equals_the_png_folder_path(tmp_path, frames, untrained_ckpt, kind):
    fr, intr = frames
    folder = tmp_path / "pngs"
    folder.mkdir()
    for i, (c, d) in enumerate(fr):
        RGBDFrame(c, d).save(folder / f"{i}_color.png", folder / f"{i}_depth.png")
    CameraRig.from_intrinsics(intr).save(folder / "rig.yaml")
    bag = bw.write(tmp_path / ("rec.bag" if kind == "ros1" else "rec"), _recording(frames), kind)
    assert _detect(folder, untrained_ckpt, tmp_path / "o_png") == 0
    assert _detect(bag, untrained_ckpt, tmp_path / "o_bag") == 0
    png, got = _docs(tmp_path / "o_png"), _docs(tmp_path / "o_bag")
    assert len(got) == 4 and sum(len(d["targets"]) for d in got) > 0
    assert [_comparable(d) for d in got] == [_comparable(d) for d in png]
    assert [d["frame_id"] for d in got] == [f"f{i:06d}_{T0 + i * DT}" for i in range(4)]
    xyz = [t["points"]["cut"]["xyz_camera"] for d in got for t in d["targets"]]
    assert any(v is not None and all(x is not None for x in v) for v in xyz)  # 3D: rig used
    for d in got:
        assert (tmp_path / "o_bag" / f"{d['frame_id']}.json").is_file()
        assert (tmp_path / "o_bag" / "overlays" / f"{d['frame_id']}.png").is_file()


def test_hand_eye_from_tf_and_a_file_that_replaces_it(tmp_path, frames, untrained_ckpt):
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    T[:3, 3] = [0.2, 0.0, 0.8]
    rec = _recording(frames, tfs=[bw.Tf("base_link", bw.COLOR_FRAME, T)])
    bag = bw.write(tmp_path / "rec", rec, "mcap")
    assert _detect(bag, untrained_ckpt, tmp_path / "o", "--base-frame", "base_link") == 0
    res = HarvestResult.from_json(next((tmp_path / "o").glob("f000000_*.json")))
    ok = np.isfinite(res.xyz_camera).all(axis=1)
    assert ok.any()
    np.testing.assert_allclose(res.xyz_base[ok], res.xyz_camera[ok] @ T[:3, :3].T + T[:3, 3],
                               atol=1e-6)  # fmt: skip
    (tmp_path / "he.yaml").write_text(f"T_base_camera: {np.eye(4).tolist()}\n")
    assert _detect(bag, untrained_ckpt, tmp_path / "o2", "--base-frame", "base_link",
                   "--hand-eye", tmp_path / "he.yaml") == 0  # fmt: skip
    res2 = HarvestResult.from_json(next((tmp_path / "o2").glob("f000000_*.json")))
    ok2 = np.isfinite(res2.xyz_camera).all(axis=1)
    np.testing.assert_allclose(res2.xyz_base[ok2], res2.xyz_camera[ok2], atol=1e-9)


def test_a_missing_tf_chain_is_one_line_before_any_output(tmp_path, frames, untrained_ckpt,
                                                          capsys):  # fmt: skip
    bag = bw.write(tmp_path / "rec", _recording(frames), "mcap")
    assert _detect(bag, untrained_ckpt, tmp_path / "o", "--base-frame", "base_link") == 2
    err = capsys.readouterr().err
    assert err.startswith("pickpoint detect: error: ") and "has no /tf or /tf_static" in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_depth_without_camera_info_says_no_3d_once_and_rig_flag_restores_it(
    tmp_path, frames, untrained_ckpt, capsys
):
    _, intr = frames
    bag = bw.write(tmp_path / "rec", _recording(frames, info=None), "mcap")
    assert _detect(bag, untrained_ckpt, tmp_path / "o") == 0
    err = capsys.readouterr().err
    assert err.count("pickpoint detect: warning: no camera rig (intrinsics) given") == 1
    assert "note: no CameraInfo beside /camera/color/image_raw" in err
    CameraRig.from_intrinsics(intr).save(tmp_path / "rig.yaml")
    assert _detect(bag, untrained_ckpt, tmp_path / "o2", "--rig", tmp_path / "rig.yaml") == 0
    assert "no camera rig" not in capsys.readouterr().err


def test_a_topic_that_is_not_there_is_one_line_listing_the_image_topics(
    tmp_path, frames, untrained_ckpt, capsys
):
    bag = bw.write(tmp_path / "rec", _recording(frames), "mcap")
    code = _detect(bag, untrained_ckpt, tmp_path / "o", "--color-topic", "/camera/rgb",
                   "--depth-topic", bw.DEPTH_TOPIC)  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--color-topic /camera/rgb is not in the recording" in err
    assert "image topics there are: /camera/aligned_depth_to_color/image_raw (" in err
    assert "/camera/color/image_raw (sensor_msgs/Image, rgb8)" in err
    assert not (tmp_path / "o").exists()
    c, d = frames[0][0]
    RGBDFrame(c, d).save(tmp_path / "a_color.png", tmp_path / "a_depth.png")
    assert _detect(tmp_path, untrained_ckpt, tmp_path / "o", "--color-topic", "/x") == 2
    assert "--color-topic is for ROS recordings" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
def test_a_truncated_bag_processes_the_frames_before_the_damage_then_counts_a_failure(
    tmp_path, frames, untrained_ckpt, capsys, kind
):
    fr, intr = frames
    rec = _recording(frames)
    n = 12
    rec.colors = [fr[i % 4][0] for i in range(n)]
    rec.depths = [fr[i % 4][1] for i in range(n)]
    rec.color_stamps = [T0 + i * DT for i in range(n)]
    rec.depth_stamps = [s + 1_000_000 for s in rec.color_stamps]
    bag = bw.write(tmp_path / ("rec.bag" if kind == "ros1" else "rec"), rec, kind)
    bw.truncate(bag if bag.is_file() else bw.storage_file(bag), 0.7)
    out = tmp_path / "o"
    assert _detect(bag, untrained_ckpt, out) == 1
    cap = capsys.readouterr()
    done = len(_docs(out))
    assert 1 <= done < n
    assert f"pickpoint detect: skipped the rest of {bag}: the " in cap.err
    assert "cannot be read on" in cap.err and "Traceback" not in cap.err
    assert f"{done} frames, " in cap.out and ", 1 failed; results in" in cap.out
    assert "1 frame(s) failed:" in cap.err


def test_ctrl_c_in_a_bag_run_finishes_the_frame_and_exits_130(
    tmp_path, frames, untrained_ckpt, capsys, monkeypatch
):
    bag = bw.write(tmp_path / "rec", _recording(frames), "mcap")
    real = HarvestPerception.__call__
    calls = []

    def call(self, frame, frame_id=None):
        calls.append(frame_id)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)
        return real(self, frame, frame_id)

    monkeypatch.setattr(HarvestPerception, "__call__", call)
    assert _detect(bag, untrained_ckpt, tmp_path / "o") == 130
    cap = capsys.readouterr()
    assert len(calls) == 2 and len(_docs(tmp_path / "o")) == 2
    assert "stopped after 2 of 4 frames" in cap.out
    assert "interrupted: stopped after 2 of 4 frame(s)" in cap.err


def test_max_frames_and_the_on_frame_hook(tmp_path, frames, untrained_ckpt):
    bag = bw.write(tmp_path / "rec", _recording(frames), "mcap")
    seen = []
    results, failures = run_detect(
        bag, tmp_path / "o", model=str(untrained_ckpt), quiet=True, max_frames=3,
        on_frame=lambda item, frame, res: seen.append((item.stamp_ns, frame.shape, res.frame_id)),
    )  # fmt: skip
    assert len(results) == 3 and not failures
    assert seen == [(T0 + i * DT, (240, 320), f"f{i:06d}_{T0 + i * DT}") for i in range(3)]


def test_an_opened_source_can_be_given(tmp_path, frames, untrained_ckpt):
    from pickpoint.rgbd.sources import open_source

    bag = bw.write(tmp_path / "rec", _recording(frames), "mcap")
    results, _ = run_detect(open_source(bag), tmp_path / "o", model=str(untrained_ckpt),
                            quiet=True)  # fmt: skip
    assert len(results) == 4
    # an already loaded hand-eye is used as is, and still validated as a rigid motion
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 1.2]
    low = PerceptionConfig(conf=0.001, imgsz=160)
    results, _ = run_detect(open_source(bag), tmp_path / "o2", hand_eye=T,
                            model=str(untrained_ckpt), config=low, quiet=True)  # fmt: skip
    compared = 0
    for r in results:
        ok = np.isfinite(r.xyz_camera[:, 0])
        np.testing.assert_allclose(r.xyz_base[ok], r.xyz_camera[ok] + T[:3, 3])
        compared += int(ok.sum())
    assert compared > 0
    with pytest.raises(CalibrationError, match="T_base_camera rotation block is not orthonormal"):
        run_detect(open_source(bag), tmp_path / "o3", hand_eye=np.diag([2.0, 3.0, 1.0, 1.0]),
                   model=str(untrained_ckpt), quiet=True)  # fmt: skip


def test_bag_info_prints_the_topics_and_a_detect_line(tmp_path, frames, capsys):
    bag = bw.write(tmp_path / "rec.bag", _recording(frames, color_encoding="jpeg"), "ros1")
    assert main(["bag-info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{bag}: ROS 1 bag, 3 topic(s)")
    assert "/camera/color/image_raw" in out and "rgb8; jpeg compressed bgr8" in out
    assert "30.0" in out and "320x240" in out
    assert f"e.g. pickpoint detect {bag} --color-topic /camera/color/image_raw --depth-topic" in out
    assert main(["bag-info", str(bag), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["topic"] for r in rows} == {bw.COLOR_TOPIC, bw.DEPTH_TOPIC, bw.INFO_TOPIC}
    assert main(["bag-info", str(tmp_path / "nope.mcap")]) == 2
    assert "recording not found" in capsys.readouterr().err
    shutil.rmtree(tmp_path / "o", ignore_errors=True)


def test_write_bag_round_trips_frames_and_results_through_the_cli(tmp_path, frames,
                                                                  untrained_ckpt):  # fmt: skip
    """bag in -> detect --write-bag -> the recording holds every result (from_ros2 of its
    messages equals the JSON detect wrote) and its frames read back as a source."""
    from pickpoint.pipeline.ros import read_result_bag
    from pickpoint.rgbd.sources import open_source

    bag = bw.write(tmp_path / "rec.bag", _recording(frames), "ros1")
    out_bag = tmp_path / "results.mcap"
    assert _detect(bag, untrained_ckpt, tmp_path / "o", "--write-bag", out_bag) == 0
    written = _docs(tmp_path / "o")
    back = list(read_result_bag(out_bag))
    assert [s for s, _ in back] == [T0 + i * DT for i in range(4)]  # the recording's stamps
    for doc, (_, res) in zip(written, back, strict=True):
        assert _comparable(res.to_dict()) == _comparable(doc)
    src = open_source(out_bag)
    first = next(iter(src)).load()
    np.testing.assert_array_equal(first.color, frames[0][0][0])
    assert src.rig.color == frames[1]
    # an existing recording is refused before any frame is processed
    assert _detect(bag, untrained_ckpt, tmp_path / "o2", "--write-bag", out_bag) == 2
    assert not (tmp_path / "o2" / "results.jsonl").exists()
