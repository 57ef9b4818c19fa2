"""Dataclass configurations from mappings and YAML files, with errors that name the file.

Shared by the rooms' configuration dataclasses (e.g. ``ObstacleConfig``, ``PickConfig``): an
unknown key is refused with the known ones listed, a file that is not a mapping is refused with
an example of what is expected, and every :class:`~pickpoint.errors.ConfigError` raised while
building is prefixed with the file's path (docs/trust.md: every message names the file and
field).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

from pickpoint.errors import ConfigError
from pickpoint.files import read_yaml

__all__ = ["check_known_keys", "load_config_file"]

T = TypeVar("T")


def check_known_keys(cls: type, data: Any) -> dict[str, Any]:
    """``data`` as a dict after checking it is a mapping whose keys are fields of ``cls``.

    Raises:
        ConfigError: not a mapping, or keys that are not fields (all of them named, with the
            known fields listed).
    """
    name = cls.__name__
    if not isinstance(data, Mapping):
        raise ConfigError(f"{name} must be a mapping of field: value, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(str(k) for k in data if k not in known)
    if unknown:
        raise ConfigError(
            f"unknown {name} keys {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    return dict(data)


def load_config_file(
    path: str | Path, from_dict: Callable[[Mapping[str, Any]], T], what: str, example: str
) -> T:
    """Read a YAML (or JSON) file and build a configuration with ``from_dict``.

    Args:
        path: the file; an empty file means all defaults.
        from_dict: the dataclass's ``from_dict``.
        what: the file's role in messages ("obstacle config file").
        example: one ``key: value`` shown when the file is not a mapping ("red_m: 1.0").

    Raises:
        FileFormatError: missing, unreadable or invalid YAML (:func:`pickpoint.files.read_yaml`).
        ConfigError: not a mapping, or a bad key or value; the message starts with ``path``.
    """
    data = read_yaml(path, what)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{path}: a {what} must be a mapping of fields ({example}, ...), got a "
            f"{type(data).__name__}"
        )
    try:
        return from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
