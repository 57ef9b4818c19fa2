"""One error style for every command: one line and an exit code, a traceback only on request."""

import pytest

import pickpoint.demo
from pickpoint.cli import main
from pickpoint.errors import ConfigError


def _raising(exc):
    def handler(args):
        raise exc

    return handler


@pytest.fixture
def demo_raises(monkeypatch):
    """Make ``pickpoint demo`` raise the given exception (the handler is looked up when the
    parser is built, i.e. on each ``main`` call)."""
    monkeypatch.delenv("PICKPOINT_DEBUG", raising=False)

    def install(exc):
        monkeypatch.setattr(pickpoint.demo, "_cmd_demo", _raising(exc))

    return install


CASES = {
    "pickpoint error": (
        ConfigError("cfg.yaml: near_mm must be a number"),
        2,
        "pickpoint demo: error: cfg.yaml: near_mm must be a number\n",
    ),
    "multi-line message": (
        ConfigError("x.yaml: not valid YAML (while parsing\n  in line 1\n    ^)"),
        2,
        "pickpoint demo: error: x.yaml: not valid YAML (while parsing in line 1 ^)\n",
    ),
    "ctrl-c": (KeyboardInterrupt(), 130, "pickpoint demo: interrupted\n"),
    "ctrl-c with what was kept": (
        KeyboardInterrupt("stopped after 3 of 9 frames"),
        130,
        "pickpoint demo: interrupted: stopped after 3 of 9 frames\n",
    ),
    "bug": (
        ZeroDivisionError("division by zero"),
        3,
        "pickpoint demo: internal error: ZeroDivisionError: division by zero (run with --debug "
        "for the traceback)\n",
    ),
    "bug without a message": (
        RuntimeError(),
        3,
        "pickpoint demo: internal error: RuntimeError (run with --debug for the traceback)\n",
    ),
    "file system": (
        FileNotFoundError(2, "No such file or directory", "runs/x"),
        3,
        "pickpoint demo: internal error: FileNotFoundError: [Errno 2] No such file or directory: "
        "'runs/x' (run with --debug for the traceback)\n",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_one_line_and_exit_code(demo_raises, capsys, case):
    exc, code, line = CASES[case]
    demo_raises(exc)
    assert main(["demo"]) == code
    cap = capsys.readouterr()
    assert cap.err == line and cap.out == ""


def test_a_huge_internal_message_is_cut(demo_raises, capsys):
    demo_raises(ValueError("x" * 5000))
    assert main(["demo"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 700 and "x..." in err


@pytest.mark.parametrize(
    "argv, env",
    [(["--debug", "demo"], None), (["demo", "--debug"], None), (["demo"], "1")],
)
def test_debug_flag_or_environment_shows_the_traceback(demo_raises, capsys, monkeypatch, argv,
                                                       env):  # fmt: skip
    if env:
        monkeypatch.setenv("PICKPOINT_DEBUG", env)
    demo_raises(ZeroDivisionError("division by zero"))
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):")
    assert "ZeroDivisionError: division by zero\n" in err
    assert err.endswith("pickpoint demo: internal error: ZeroDivisionError: division by zero "
                        "(run with --debug for the traceback)\n")  # fmt: skip


@pytest.mark.parametrize("exc, code", [(ConfigError("bad"), 2), (KeyboardInterrupt(), 130)])
def test_debug_traceback_for_every_kind(demo_raises, capsys, exc, code):
    demo_raises(exc)
    assert main(["--debug", "demo"]) == code
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):") and type(exc).__name__ in err


def test_debug_zero_is_off(demo_raises, capsys, monkeypatch):
    monkeypatch.setenv("PICKPOINT_DEBUG", "0")
    demo_raises(ZeroDivisionError("division by zero"))
    assert main(["demo"]) == 3
    assert "Traceback" not in capsys.readouterr().err


def test_usage_errors_stay_argparse_ones(capsys):
    with pytest.raises(SystemExit) as info:
        main(["detect"])  # missing SOURCE and --out
    assert info.value.code == 2
    assert (
        "pickpoint detect: error: the following arguments are required" in capsys.readouterr().err
    )


def test_a_real_error_path_is_one_line(tmp_path, capsys):
    # no handler patched: a hand-eye file that is a YAML list of text
    (tmp_path / "he.yaml").write_text("- [a, b]\n")
    (tmp_path / "c.png").write_bytes(b"")
    code = main(["detect", str(tmp_path / "c.png"), "--hand-eye", str(tmp_path / "he.yaml"),
                 "--out", str(tmp_path / "out")])  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"pickpoint detect: error: {tmp_path / 'he.yaml'}: T_base_camera must be")
    assert err.count("\n") == 1


def test_debug_shows_the_traceback_of_each_skipped_frame_and_is_undone(tmp_path, capsys):
    import logging

    (tmp_path / "a_color.png").write_bytes(b"not a png")
    (tmp_path / "a_depth.png").write_bytes(b"not a png")
    code = main(["detect", str(tmp_path), "--debug", "--model", "default", "--out",
                 str(tmp_path / "out"), "--imgsz", "64"])  # fmt: skip
    assert code == 1
    err = capsys.readouterr().err
    assert f"pickpoint: debug: pickpoint.pipeline.commands: frame {tmp_path / 'a_color.png'} " \
           "failed\nTraceback (most recent call last):" in err  # fmt: skip
    assert f"pickpoint detect: skipped {tmp_path / 'a_color.png'}: not a readable image" in err
    log = logging.getLogger("pickpoint")
    assert log.level == logging.NOTSET and not log.handlers  # nothing left for later commands
