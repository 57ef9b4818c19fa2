import pytest

from pickpoint.errors import ConfigError, FileFormatError
from pickpoint.files import read_yaml
from pickpoint.pipeline import PerceptionConfig


def test_read_yaml_values_and_errors(tmp_path):
    (tmp_path / "ok.yaml").write_text("a: 1\nb: [2, 3]\n")
    assert read_yaml(tmp_path / "ok.yaml") == {"a": 1, "b": [2, 3]}
    (tmp_path / "ok.json").write_text('{"a": 1}')
    assert read_yaml(tmp_path / "ok.json") == {"a": 1}
    with pytest.raises(FileFormatError, match="missing.yaml: config file not found"):
        read_yaml(tmp_path / "missing.yaml", "config file")
    (tmp_path / "bad.yaml").write_text("a: [1, 2\n")
    with pytest.raises(FileFormatError, match="bad.yaml: file is not valid YAML"):
        read_yaml(tmp_path / "bad.yaml")
    (tmp_path / "dir.yaml").mkdir()
    with pytest.raises(FileFormatError, match="dir.yaml: is a directory, expected a config"):
        read_yaml(tmp_path / "dir.yaml", "config")
    (tmp_path / "latin1.yaml").write_bytes(b"a: caf\xe9\n")
    with pytest.raises(FileFormatError, match=r"latin1.yaml: file is not UTF-8 text \(byte 6"):
        read_yaml(tmp_path / "latin1.yaml")
    (tmp_path / "deep.yaml").write_text("[" * 100_000)
    with pytest.raises(FileFormatError, match="deep.yaml"):
        read_yaml(tmp_path / "deep.yaml")
    (tmp_path / "empty.yaml").write_text("  \n")
    assert read_yaml(tmp_path / "empty.yaml") is None


def test_perception_config_file(tmp_path):
    (tmp_path / "c.yaml").write_text("conf: 0.5\nordering: top_down\n")
    cfg = PerceptionConfig.load(tmp_path / "c.yaml")
    assert cfg.conf == 0.5 and cfg.ordering == "top_down" and cfg.far_mm == 1000.0
    (tmp_path / "u.yaml").write_text("confidence: 0.5\n")
    with pytest.raises(ConfigError, match="u.yaml: unknown PerceptionConfig keys"):
        PerceptionConfig.load(tmp_path / "u.yaml")
    with pytest.raises(FileFormatError, match="config file not found"):
        PerceptionConfig.load(tmp_path / "none.yaml")


def test_mark_incomplete_then_check_complete_refuses(tmp_path):
    from pickpoint.files import INCOMPLETE_MARKER, check_complete, mark_incomplete

    marker = mark_incomplete(tmp_path / "a" / "b", "being written")
    assert marker == tmp_path / "a" / "b" / INCOMPLETE_MARKER
    assert marker.read_text(encoding="utf-8") == "being written\n"
    with pytest.raises(FileFormatError, match="incomplete"):
        check_complete(tmp_path / "a" / "b")
    marker.unlink()
    check_complete(tmp_path / "a" / "b")


def test_check_out_folder_refuses_a_file_and_a_path_below_a_file(tmp_path):
    from pickpoint.errors import FileFormatError
    from pickpoint.files import check_out_folder

    (tmp_path / "f").write_text("x")
    assert check_out_folder(tmp_path / "new" / "run") == tmp_path / "new" / "run"
    assert not (tmp_path / "new").exists()  # nothing is written
    with pytest.raises(FileFormatError, match=r"--out .*/f exists and is not a folder"):
        check_out_folder(tmp_path / "f")
    with pytest.raises(FileFormatError, match=r"/f is a file, so the folder cannot be made"):
        check_out_folder(tmp_path / "f" / "sub", option="--report")
