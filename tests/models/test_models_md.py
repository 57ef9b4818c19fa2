"""``pickpoint models --write`` regenerates docs/models.md above the hand-written mark and keeps
what follows it (the training-speed notes live there)."""

from pickpoint.models import complexity


def test_write_models_md_keeps_the_hand_written_part(tmp_path, monkeypatch):
    monkeypatch.setattr(complexity, "measure_all", lambda imgsz=640: [])
    doc = tmp_path / "models.md"
    tail = "\n\n## Training speed\n\nkept word for word.\n"
    doc.write_text("# stale generated text\n\n" + complexity.HAND_WRITTEN_MARK + tail)
    complexity.write_models_md(doc)
    text = doc.read_text()
    assert text.startswith("# Model zoo\n") and "stale generated" not in text
    assert text.endswith(complexity.HAND_WRITTEN_MARK + tail)
    assert text.count(complexity.HAND_WRITTEN_MARK) == 1
    complexity.write_models_md(doc)  # idempotent
    assert doc.read_text() == text
    fresh = tmp_path / "new.md"  # without the mark, nothing is appended
    complexity.write_models_md(fresh)
    assert complexity.HAND_WRITTEN_MARK not in fresh.read_text()
