"""``pickpoint synth --workers N``: serial bytes, clean stops, bad values refused."""

from __future__ import annotations

import hashlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import pickpoint.data.frame_writer as fw
import pickpoint.data.writer as writer
from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator, SynthParams
from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import INCOMPLETE_MARKER

ARGS = ["--n", "5", "--seed", "4", "--size", "96x72", "--quiet", "--split", "3:1:1"]


def _sha_tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("task", ["bunch", "tomato"])
def test_two_workers_write_the_same_bytes_as_one(tmp_path: Path, task: str) -> None:
    extra = ["--task", task, "--coco", "--labelme", "--contact-sheet"]
    serial, par = tmp_path / "serial", tmp_path / "par"
    assert main(["synth", "--out", str(serial), *ARGS, *extra]) == 0
    assert main(["synth", "--out", str(par), *ARGS, *extra, "--workers", "2"]) == 0
    a, b = _sha_tree(serial), _sha_tree(par)
    # every file: raw PNGs and JSON, images, labels, COCO, LabelMe, sheet, data.yaml, synth.yaml
    assert len(a) == 5 * 7 + 7 and "synth.yaml" in a and "data.yaml" in a
    assert a == b


def test_augmented_copies_with_workers(tmp_path: Path) -> None:
    serial, par = tmp_path / "serial", tmp_path / "par"
    assert main(["synth", "--out", str(serial), *ARGS, "--augment", "x5"]) == 0
    assert main(["synth", "--out", str(par), *ARGS, "--augment", "x5", "--workers", "3"]) == 0
    assert _sha_tree(serial) == _sha_tree(par)


@pytest.mark.parametrize("value", ["0", "-2", "1.5", "two", ""])
def test_bad_workers_are_refused(tmp_path: Path, capsys, value: str) -> None:  # noqa: ANN001
    with pytest.raises(SystemExit) as info:
        main(["synth", "--out", str(tmp_path / "x"), *ARGS, "--workers", value])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"--workers {value!r}: expected an integer >= 1 (number of worker processes)" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("value", [0, -1, 2.0, True, "2"])
def test_write_dataset_refuses_bad_workers(tmp_path: Path, value) -> None:  # noqa: ANN001
    with pytest.raises(ConfigError, match=r"synth: --workers must be an integer >= 1"):
        writer.write_dataset(tmp_path / "x", 2, workers=value, progress=False)
    assert not (tmp_path / "x").exists()


def test_lychee_refuses_workers(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not available for --task lychee"):
        writer.write_dataset(tmp_path / "x", 2, task="lychee", workers=2, progress=False)


@pytest.fixture
def thread_workers(monkeypatch):
    """Run ``write_parallel`` on threads in this process (so that monkeypatches apply) while
    keeping its ordering, look-ahead and shutdown logic."""
    real = fw.write_parallel

    def fake(n, workers, job):  # noqa: ANN001, ANN202
        w = fw.FrameWriter(job)
        ex = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="test-synth-worker")
        return real(n, workers, job, executor=ex, work=lambda i: w.write(i, fw._call))

    monkeypatch.setattr(writer, "write_parallel", fake)


def test_ctrl_c_with_workers_reports_frames_and_keeps_the_marker(
    tmp_path: Path,
    monkeypatch,
    thread_workers,  # noqa: ANN001
) -> None:
    real = SceneGenerator.frame

    def frame(self, i):  # noqa: ANN001, ANN202
        if i == 3:
            raise KeyboardInterrupt
        return real(self, i)

    monkeypatch.setattr(SceneGenerator, "frame", frame)
    out = tmp_path / "ds"
    params = SynthParams(width=96, height=72)
    with pytest.raises(KeyboardInterrupt) as info:
        writer.write_dataset(out, 8, params=params, progress=False, workers=2)
    assert str(info.value) == (
        f"stopped after 3 of 8 frames; {out} is incomplete and keeps {INCOMPLETE_MARKER} "
        "(write it again with --overwrite)"
    )
    assert (out / INCOMPLETE_MARKER).is_file() and not (out / "data.yaml").exists()
    import threading

    assert not [t for t in threading.enumerate() if t.name.startswith("test-synth-worker")]


def test_an_error_in_a_real_worker_is_raised_with_its_message(tmp_path: Path) -> None:
    """Spawned workers: a frame that cannot be written stops the run with the worker's
    PickpointError, its type and message intact."""
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    params = SynthParams(width=64, height=48)
    job = fw.FrameJob(blocker / "ds", 0, params, "bunch", "bgrd", "none", 0, False,
                      {f"synth_s0_{i:06d}": "train" for i in range(4)}, ("a", "b"), ("p1",),
                      (0,))  # fmt: skip
    with pytest.raises(FileFormatError, match=r"_color\.png: OpenCV could not write the image"):
        list(fw.write_parallel(4, 2, job))
