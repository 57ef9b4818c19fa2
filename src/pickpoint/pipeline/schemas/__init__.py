"""JSON Schemas (draft 2020-12) of the documents pickpoint writes, shipped with the package.

``harvest_result-2.json`` describes ``pickpoint.harvest_result/2``
(:meth:`pickpoint.pipeline.HarvestResult.to_dict`). A schema states the structure, the types and
the per-value ranges; :meth:`~pickpoint.pipeline.HarvestResult.from_dict` checks more (class ids
are keys of ``names``, ``order`` numbers 0..k-1, points are exactly ``point_names``, cluster
members are target indices, float32 ranges), so a document that passes the schema can still be
refused, never the reverse.
"""

from __future__ import annotations

import copy
import json
from functools import lru_cache
from importlib import resources
from typing import Any

from pickpoint.errors import ConfigError

__all__ = ["json_schema"]


@lru_cache(maxsize=4)
def _load(name: str) -> dict[str, Any]:
    text = resources.files(__name__).joinpath(name).read_text(encoding="utf-8")
    return json.loads(text)


def json_schema(version: int = 2) -> dict[str, Any]:
    """The JSON Schema of ``pickpoint.harvest_result/<version>`` as a dict (a fresh copy).

    Example:
        >>> json_schema()["properties"]["schema"]["const"]
        'pickpoint.harvest_result/2'
    """
    if version != 2:
        raise ConfigError(
            f"pickpoint ships the JSON Schema of harvest_result/2 only, not /{version}"
        )
    return copy.deepcopy(_load(f"harvest_result-{version}.json"))
