"""The shared progress bar: tqdm on stderr, drawn only on a terminal and when not quiet."""

import io

import pytest

from pickpoint.progress import progress, write


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_draws_count_and_label_on_a_terminal():
    out = Terminal()
    bar = progress(3, "synth", file=out)
    for _ in range(3):
        bar.update()
    bar.close()
    text = out.getvalue()
    assert "synth" in text and "3/3" in text and "frame/s" in text


def test_wraps_an_iterable():
    out = Terminal()
    assert list(progress(["a", "b"], "detect", file=out)) == ["a", "b"]
    assert "detect" in out.getvalue() and "2/2" in out.getvalue()


@pytest.mark.parametrize("stream, enabled", [(io.StringIO(), True), (Terminal(), False)])
def test_silent_when_not_a_terminal_or_quiet(stream, enabled):
    bar = progress(5, "synth", enabled=enabled, file=stream)
    for _ in range(5):
        bar.update()
    bar.close()
    assert stream.getvalue() == "" and bar.disable


def test_default_stream_is_stderr(capsys):
    bar = progress(2, "x")  # pytest's captured stderr is not a terminal: nothing drawn
    bar.update(2)
    bar.close()
    write("pickpoint detect: skipped a.png: unreadable")
    cap = capsys.readouterr()
    assert cap.out == "" and cap.err == "pickpoint detect: skipped a.png: unreadable\n"


def test_the_hand_written_bar_is_gone():
    import pickpoint.data.writer as writer

    assert not hasattr(writer, "Progress")
