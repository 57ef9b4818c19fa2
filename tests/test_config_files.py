"""``pickpoint.config_files``: dataclass configurations from YAML with errors naming the file."""

from __future__ import annotations

import pytest

from pickpoint.errors import ConfigError
from pickpoint.robot.harvest.planner import PickConfig
from pickpoint.robot.obstacles.config import ObstacleConfig


@pytest.mark.parametrize("cls", [PickConfig, ObstacleConfig])
def test_an_empty_file_is_the_defaults(tmp_path, cls):
    path = tmp_path / "cfg.yaml"
    path.write_text("")
    assert cls.load(path) == cls()


def test_a_list_is_refused_with_the_file_and_an_example(tmp_path):
    path = tmp_path / "pick.yaml"
    path.write_text("- force_cap_n: 10\n")
    with pytest.raises(ConfigError, match=rf"^{path}: a pick config file must be a mapping of "
                       r"fields \(force_cap_n: 10.0, ...\), got a list"):  # fmt: skip
        PickConfig.load(path)


def test_unknown_keys_are_all_named_with_the_file(tmp_path):
    path = tmp_path / "pick.yaml"
    path.write_text("force_cap: 10\nspeed: 1\n")
    with pytest.raises(ConfigError, match=rf"^{path}: unknown PickConfig keys force_cap, speed; "
                       "known: .*force_cap_n"):  # fmt: skip
        PickConfig.load(path)
    with pytest.raises(ConfigError, match="ObstacleConfig must be a mapping of field: value"):
        ObstacleConfig.from_dict([1, 2])
