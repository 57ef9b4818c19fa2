"""``PerceptionConfig``: wrong-typed values are refused naming the field and the expected type."""

import pytest

from pickpoint.cli import main
from pickpoint.errors import ConfigError
from pickpoint.pipeline import PerceptionConfig

WRONG = {
    "near_mm": ("abc", "PerceptionConfig.near_mm must be a finite number, got 'abc' (str)"),
    "far_mm": (True, "PerceptionConfig.far_mm must be a finite number, got True (bool)"),
    "conf": ([1], "PerceptionConfig.conf must be a finite number, got [1] (list)"),
    "iou": (float("nan"), "PerceptionConfig.iou must be a finite number, got nan (float)"),
    "keypoint_conf": (False, "PerceptionConfig.keypoint_conf must be a finite number"),
    "depth_percentile": ("10", "PerceptionConfig.depth_percentile must be a finite number"),
    "surface_margin_mm": ("x", "surface_margin_mm must be a finite number or null, got 'x'"),
    "merge_radius_mm": (float("inf"), "merge_radius_mm must be a finite number or null, got inf"),
    "imgsz": (1.5, "PerceptionConfig.imgsz must be an integer or null, got 1.5 (float)"),
    "depth_window_px": (4.0, "PerceptionConfig.depth_window_px must be an integer, got 4.0"),
    "depth_window_growth": (True, "depth_window_growth must be an integer, got True (bool)"),
    "ordering": (3, "PerceptionConfig.ordering must be a strategy name (text), got 3 (int)"),
    "pickable_names": (5, "PerceptionConfig.pickable_names must be a list of class names, got 5"),
    "device": (1.5, "PerceptionConfig.device must be a torch device name"),
}


@pytest.mark.parametrize("field", sorted(WRONG))
def test_wrong_type_names_field_and_expected_type(field):
    value, expected = WRONG[field]
    for build in (lambda: PerceptionConfig(**{field: value}),
                  lambda: PerceptionConfig.from_dict({field: value})):  # fmt: skip
        with pytest.raises(ConfigError) as info:
            build()
        assert expected in str(info.value)


def test_text_pickable_names_is_not_split_into_letters():
    with pytest.raises(ConfigError, match="pickable_names must be a list of class names"):
        PerceptionConfig(pickable_names="pickable")
    with pytest.raises(ConfigError, match=r"pickable_names\[1\] must be a class name \(text\)"):
        PerceptionConfig(pickable_names=["pickable", 0])


def test_values_are_normalised():
    cfg = PerceptionConfig.from_dict({"near_mm": 250, "imgsz": 320, "pickable_names": ["a", "b"],
                                      "device": 0})  # fmt: skip
    assert cfg.near_mm == 250.0 and isinstance(cfg.near_mm, float)
    assert cfg.pickable_names == ("a", "b") and cfg.device == "0" and cfg.imgsz == 320
    assert PerceptionConfig.from_dict(cfg.to_dict()) == cfg


def test_ranges_still_checked_with_values_in_the_message():
    with pytest.raises(ConfigError, match=r"PerceptionConfig.conf must be in \[0, 1\], got 1.5"):
        PerceptionConfig(conf=1.5)
    with pytest.raises(ConfigError, match="merge_radius_mm must be >= 0 or null, got -1.0"):
        PerceptionConfig(merge_radius_mm=-1)
    with pytest.raises(ConfigError, match="imgsz must be >= 32 or null, got 16"):
        PerceptionConfig(imgsz=16)


def test_yaml_files(tmp_path):
    (tmp_path / "list.yaml").write_text("- near_mm: 300\n")
    with pytest.raises(ConfigError) as info:
        PerceptionConfig.load(tmp_path / "list.yaml")
    assert str(info.value) == (
        f"{tmp_path / 'list.yaml'}: a config file must be a mapping of PerceptionConfig fields "
        "(near_mm: 300, ...), got a list"
    )
    (tmp_path / "bad.yaml").write_text("near_mm: abc\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: PerceptionConfig.near_mm must be a finite"):
        PerceptionConfig.load(tmp_path / "bad.yaml")
    (tmp_path / "keys.yaml").write_text("1: 2\nnear: 3\n")
    expected = "unknown PerceptionConfig keys 'near', 1; known: backend, box_depth_percentile,"
    with pytest.raises(ConfigError, match=expected):
        PerceptionConfig.load(tmp_path / "keys.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert PerceptionConfig.load(tmp_path / "empty.yaml") == PerceptionConfig()


def test_detect_with_a_wrong_config_is_one_line(tmp_path, capsys):
    (tmp_path / "cfg.yaml").write_text("conf: [1]\n")
    (tmp_path / "x.png").write_bytes(b"")
    code = main(["detect", str(tmp_path / "x.png"), "--config", str(tmp_path / "cfg.yaml"),
                 "--out", str(tmp_path / "out")])  # fmt: skip
    assert code == 2
    assert capsys.readouterr().err == (
        f"pickpoint detect: error: {tmp_path / 'cfg.yaml'}: PerceptionConfig.conf must be a "
        "finite number, got [1] (list)\n"
    )
