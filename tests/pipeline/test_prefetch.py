"""The bounded queues of ``pickpoint detect`` (pipeline/prefetch.py): source order kept, load
failures and source failures handed out in place, at most ``limit`` read, a consumer that stops
early never leaves the reader blocked, and a folder run with prefetch gives the same bytes as one
frame after another."""

import hashlib
import threading
import time

import pytest

from pickpoint.cli import main
from pickpoint.errors import PickpointError
from pickpoint.pipeline.prefetch import OrderedWriter, Prefetcher
from tests.pipeline.conftest import write_pairs


def _load(x):
    if x == 3:
        raise ValueError("bad three")
    return x * 10


@pytest.mark.parametrize("depth", [0, 1, 4])
def test_items_come_out_loaded_in_source_order_with_failures_in_place(depth):
    got = list(Prefetcher(iter(range(6)), _load, depth))
    assert [s[0] for s in got] == ["frame", "frame", "frame", "error", "frame", "frame"]
    assert [s[2] for s in got if s[0] == "frame"] == [0, 10, 20, 40, 50]
    assert got[3][1] == 3 and str(got[3][2]) == "bad three"


@pytest.mark.parametrize("depth", [0, 2])
def test_limit_reads_no_more_than_asked(depth):
    read = []

    def items():
        for i in range(100):
            read.append(i)
            yield i

    p = Prefetcher(items(), lambda x: x, depth, limit=3)
    assert [s[2] for s in p] == [0, 1, 2]
    assert p.exhausted
    p.close()
    assert read == [0, 1, 2]


@pytest.mark.parametrize("depth", [0, 3])
def test_a_source_error_ends_the_stream_and_other_errors_reach_the_consumer(depth):
    def damaged():
        yield 1
        raise PickpointError("rec.bag: truncated chunk")

    got = list(Prefetcher(damaged(), lambda x: x, depth, source_errors=(PickpointError,)))
    assert got[0] == ("frame", 1, 1)
    assert got[1][0] == "source_error" and str(got[1][1]) == "rec.bag: truncated chunk"

    def broken():
        yield 1
        raise RuntimeError("driver died")

    with pytest.raises(RuntimeError, match="driver died"):
        list(Prefetcher(broken(), lambda x: x, depth, source_errors=(PickpointError,)))


def test_a_consumer_that_stops_early_leaves_no_reader_behind():
    p = Prefetcher(iter(range(10_000)), lambda x: x, depth=2)
    for step in p:
        if step[2] == 5:
            break
    p.close()  # the reader was blocked on the full queue: close unblocks and joins it
    assert p._thread is not None and not p._thread.is_alive()
    assert not p.exhausted


@pytest.mark.parametrize("depth", [0, 1, 3])
def test_writer_runs_tasks_in_order_and_reports_a_failure(depth):
    done = []
    w = OrderedWriter(depth)
    for i in range(20):
        w.submit(lambda i=i: (time.sleep(0.001 * (i % 3)), done.append(i)))
    w.close()
    assert done == list(range(20))

    w = OrderedWriter(depth)

    def boom():
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        w.submit(boom)
        w.close()


def test_writer_runs_in_its_own_thread_only_with_a_depth():
    names = []
    for depth in (0, 2):
        w = OrderedWriter(depth)
        w.submit(lambda: names.append(threading.current_thread().name))
        w.close()
    assert names == ["MainThread", "detect-writer"]


def test_negative_depths_are_refused():
    with pytest.raises(ValueError, match="prefetch depth must be >= 0, got -1"):
        Prefetcher(iter(()), lambda x: x, -1)
    with pytest.raises(ValueError, match="writer depth must be >= 0, got -2"):
        OrderedWriter(-2)


def _digest(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def test_detect_with_prefetch_gives_the_same_results_and_overlays_as_one_frame_after_another(
    tmp_path, toy_rgbd, untrained_ckpt, capsys
):
    d = write_pairs(tmp_path / "frames", [f"f{i}" for i in range(6)], toy_rgbd)
    (d / "f3_color.png").write_bytes(b"not a png")  # a failure in the middle keeps its place
    outs = {}
    for n in (0, 4):
        out = tmp_path / f"out{n}"
        args = ["--imgsz", "160", "--conf", "0.001", "--prefetch", str(n), "--quiet"]
        code = main(["detect", str(d), "--model", str(untrained_ckpt), "--out", str(out), *args])
        assert code == 1  # the broken frame
        outs[n] = out
        err = capsys.readouterr().err
        assert f"skipped {d / 'f3_color.png'}: not a readable image" in err
    a, b = _digest(outs[0]), _digest(outs[4])
    assert sorted(a) == sorted(b) and len([k for k in a if k.endswith(".json")]) == 5
    assert "results.jsonl" in a
    # timings_ms differ run to run: compare everything but them
    import json

    def strip(text):
        rows = [json.loads(x) for x in text.splitlines()]
        for r in rows:
            r.pop("timings_ms", None)
        return rows

    ja = strip((outs[0] / "results.jsonl").read_text())
    jb = strip((outs[4] / "results.jsonl").read_text())
    assert [r["frame_id"] for r in ja] == ["f0", "f1", "f2", "f4", "f5"]
    assert ja == jb
    for k in a:
        if k.startswith("overlays/"):
            assert a[k] == b[k], k


def test_detect_refuses_a_bad_prefetch(tmp_path, toy_rgbd, untrained_ckpt, capsys):
    d = write_pairs(tmp_path / "frames", ["a"], toy_rgbd)
    code = main(["detect", str(d), "--model", str(untrained_ckpt), "--out", str(tmp_path / "o"),
                 "--prefetch", "-1"])  # fmt: skip
    assert code != 0
    assert "--prefetch must be an integer in [0, 64], got -1" in capsys.readouterr().err


# ---- batches: several frames through one network call ------------------------------------------
def _frames(n):
    from pickpoint.data.synth import SceneGenerator, SynthParams

    gen = SceneGenerator(SynthParams(width=320, height=240), seed=11)
    return [gen.frame(i).rgbd_frame() for i in range(n)]


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_perceive_batch_gives_the_single_frame_results(backend):
    import numpy as np

    from pickpoint.pipeline import HarvestPerception

    frames = _frames(3)
    perceive = HarvestPerception("default", frames[0].rig, backend=backend)
    assert perceive.method.batches  # seed 000 keeps the default predict
    batch = perceive.perceive_batch(frames, ["a", "b", "c"])
    single = [perceive(f, frame_id=i) for f, i in zip(frames, "abc", strict=True)]
    assert [r.frame_id for r in batch] == ["a", "b", "c"]
    assert sum(len(r) for r in single) > 0
    for b, s in zip(batch, single, strict=True):
        assert np.array_equal(b.class_id, s.class_id)
        np.testing.assert_allclose(b.xyxy, s.xyxy, atol=1e-2)
        np.testing.assert_allclose(b.xyz_base, s.xyz_base, atol=1e-4)
        assert set(b.timings_ms) >= {"encode", "model", "post", "3d"}
    with pytest.raises(PickpointError, match="3 frames but 2 frame ids"):
        perceive.perceive_batch(frames, ["a", "b"])


def test_methods_that_read_the_frame_do_not_batch():
    from pickpoint.pipeline import PerceptionConfig
    from pickpoint.pipeline.methods import get_method

    names = {0: "fruit"}
    assert not get_method("ctd")(PerceptionConfig(pickable_names=("fruit",)), names).batches


def test_detect_in_batches_gives_the_frame_by_frame_results(
    tmp_path, toy_rgbd, untrained_ckpt, capsys
):
    import json

    d = write_pairs(tmp_path / "frames", [f"f{i}" for i in range(7)], toy_rgbd)
    (d / "f4_depth.png").write_bytes(b"not a png")  # a load failure between two batches
    rows = {}
    for n in (1, 3):
        out = tmp_path / f"b{n}"
        args = ["--imgsz", "160", "--conf", "0.001", "--batch-size", str(n), "--quiet"]
        code = main(["detect", str(d), "--model", str(untrained_ckpt), "--out", str(out), *args])
        assert code == 1
        assert "skipped" in capsys.readouterr().err
        rows[n] = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    assert [r["frame_id"] for r in rows[3]] == ["f0", "f1", "f2", "f3", "f5", "f6"]
    for a, b in zip(rows[1], rows[3], strict=True):
        assert a["frame_id"] == b["frame_id"] and len(a["targets"]) == len(b["targets"])
        for ta, tb in zip(a["targets"], b["targets"], strict=True):
            assert ta["class_id"] == tb["class_id"]
            diff = [abs(p - q) for p, q in zip(ta["xyxy"], tb["xyxy"], strict=True)]
            assert max(diff) < 1e-2
