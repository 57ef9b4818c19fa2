"""An interrupted ``pickpoint synth`` leaves a folder marked incomplete, and says so in one line."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import pickpoint.data.writer as writer
from pickpoint.cli import main
from pickpoint.data.synth import SceneGenerator
from pickpoint.errors import FileFormatError
from pickpoint.files import INCOMPLETE_MARKER, check_complete

ARGS = ["--n", "4", "--seed", "0", "--size", "96x72", "--quiet"]


@pytest.fixture
def interrupt_at(monkeypatch):
    """Make the generator raise KeyboardInterrupt (a Ctrl-C) when it is asked for frame k;
    records whether the marker was already there when the first frame was generated."""
    seen: dict[str, bool] = {}

    def install(k: int, out: Path, exc: BaseException | None = None):
        real = SceneGenerator.frame

        def frame(self, i):
            if i == 0:
                seen["marker_before_first_frame"] = (out / INCOMPLETE_MARKER).is_file()
            if i == k:
                raise exc or KeyboardInterrupt
            return real(self, i)

        monkeypatch.setattr(SceneGenerator, "frame", frame)
        return seen

    return install


def _writer_threads() -> list[str]:
    return [t.name for t in threading.enumerate() if t.name.startswith(writer.WRITER_THREAD_PREFIX)]


def test_interrupt_after_k_frames_keeps_the_marker(tmp_path, small_params, interrupt_at):
    out = tmp_path / "ds"
    seen = interrupt_at(3, out)
    with pytest.raises(KeyboardInterrupt) as info:
        writer.write_dataset(out, 5, params=small_params, progress=False)
    assert str(info.value) == (
        f"stopped after 3 of 5 frames; {out} is incomplete and keeps {INCOMPLETE_MARKER} "
        "(write it again with --overwrite)"
    )
    assert seen["marker_before_first_frame"]
    assert (out / INCOMPLETE_MARKER).is_file()
    assert not (out / "data.yaml").exists() and not (out / "synth.yaml").exists()
    assert len(list((out / "raw").glob("*.json"))) == 3
    assert _writer_threads() == []  # the background PNG writer was shut down
    with pytest.raises(FileFormatError) as refused:
        check_complete(out)
    assert str(refused.value) == (
        f"{out}: dataset is incomplete (its writer was interrupted; {INCOMPLETE_MARKER} is still "
        "there); write it again, e.g. with --overwrite"
    )


def test_a_write_error_also_keeps_the_marker(tmp_path, small_params, monkeypatch):
    def broken(path, img, level=1):
        raise FileFormatError(f"{path}: OpenCV could not write the image")

    monkeypatch.setattr(writer, "_imwrite", broken)
    out = tmp_path / "ds"
    with pytest.raises(FileFormatError, match="_color.png: OpenCV could not write the image"):
        writer.write_dataset(out, 3, params=small_params, progress=False)
    assert (out / INCOMPLETE_MARKER).is_file() and not (out / "data.yaml").exists()
    assert _writer_threads() == []


def test_synth_ctrl_c_is_one_line_and_exit_130(tmp_path, interrupt_at, capsys):
    out = tmp_path / "ds"
    interrupt_at(2, out)
    assert main(["synth", "--out", str(out), *ARGS]) == 130
    cap = capsys.readouterr()
    assert cap.err == (
        f"pickpoint synth: interrupted: stopped after 2 of 4 frames; {out} is incomplete and "
        f"keeps {INCOMPLETE_MARKER} (write it again with --overwrite)\n"
    )
    assert cap.out == ""


def test_a_partial_folder_needs_overwrite_and_overwrite_completes_it(
    tmp_path, interrupt_at, monkeypatch, capsys
):
    out = tmp_path / "ds"
    interrupt_at(1, out)
    assert main(["synth", "--out", str(out), *ARGS]) == 130
    monkeypatch.undo()  # the generator works again
    capsys.readouterr()
    assert main(["synth", "--out", str(out), *ARGS]) == 2
    assert capsys.readouterr().err == (
        f"pickpoint synth: error: synth: --out {out} holds an interrupted run ({INCOMPLETE_MARKER} "
        "is there); pass --overwrite to write it again, or choose a new folder\n"
    )
    assert main(["synth", "--out", str(out), *ARGS, "--overwrite"]) == 0
    assert not (out / INCOMPLETE_MARKER).exists() and (out / "data.yaml").is_file()
    check_complete(out)  # no error
    assert len(list((out / "raw").glob("*.json"))) == 4


def test_a_complete_run_has_no_marker(tmp_path, small_params):
    out = tmp_path / "ds"
    stats = writer.write_dataset(out, 2, params=small_params, progress=False)
    assert stats.frames == 2 and not (out / INCOMPLETE_MARKER).exists()
    assert (out / "synth.yaml").is_file()
    check_complete(out)


@pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")
@pytest.mark.parametrize("workers", [[], ["--workers", "2"]], ids=["serial", "workers"])
def test_a_real_sigint_leaves_no_traceback(tmp_path, workers):
    """The whole path in a real process: SIGINT while frames are being written, by this
    process or by spawned workers (``--workers 2``)."""
    out = tmp_path / "ds"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("PICKPOINT_DEBUG", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "pickpoint.cli", "synth", "--out", str(out), "--n", "5000",
         "--size", "64x48", "--quiet", *workers],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        # the child must not inherit an ignored SIGINT (a background job's): Python then
        # installs its own handler at start-up, as in a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 120  # spawned workers import the package first
        while not list((out / "raw").glob("*.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and stderr.count("\n") == 1, stderr
    assert stderr.startswith("pickpoint synth: interrupted: stopped after ")
    assert (out / INCOMPLETE_MARKER).is_file() and not (out / "data.yaml").exists()
