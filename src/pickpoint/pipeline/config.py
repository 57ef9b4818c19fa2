"""Configuration of the harvest-perception pipeline, with defaults from the papers."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.files import read_yaml
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

__all__ = ["PerceptionConfig"]


@dataclass(frozen=True)
class PerceptionConfig:
    """Settings of :class:`pickpoint.pipeline.HarvestPerception`.

    Attributes:
        near_mm, far_mm: working distance; targets whose robust depth lies outside are dropped
            and counted (seed 000 §2.1.3 keeps only the nearest truss; range from seed 002
            §2.2.2, 300-1000 mm). Also the depth-encoding range of the network input.
        imgsz: network input size; ``None`` takes the size the checkpoint was trained at
            (640 for a model without training arguments).
        conf, iou: detection confidence and NMS IoU thresholds (Ultralytics ``predict``).
            ``conf`` 0.4 is the shipped model's operating point, chosen for the best F1 of
            pickable bunches on a calibration set (generator seed 3; docs/model-card.md).
        keypoint_conf: picking points with lower keypoint confidence are reported as missing.
        depth_percentile: percentile of the valid depths in the window around the picking
            point (seed 002 §2.2.4 takes a CDF percentile; the low default finds the stem in
            front of the background, see docs/decisions.md).
        surface_margin_mm: when set, the point's depth is the median of the window's depths
            within this margin of that percentile (:func:`pickpoint.rgbd.surface_depth`),
            which removes the noise bias of a low percentile; ``None``: the plain percentile.
        depth_window_px: half-size of that window, pixels at the frame's resolution.
        depth_window_growth: how many window sizes (x1, x2, x4) to try before a picking point
            is reported without depth; 1 disables the widening.
        box_depth_percentile: percentile of the box depths for targets without a point.
        merge_radius_mm: a pickable target whose picking point lies this close (3D) to a more
            confident one's is the same bunch detected twice and is removed; ``None`` keeps all.
        ordering: harvest-order strategy, a name in ``pickpoint.pipeline.ordering.STRATEGIES``.
        pickable_names: class names that are pickable targets.
        device: torch device for the model (``"cpu"``, ``"0"``...).
    """

    near_mm: float = NEAR_MM
    far_mm: float = FAR_MM
    imgsz: int | None = None
    conf: float = 0.4
    iou: float = 0.7
    keypoint_conf: float = 0.0
    depth_percentile: float = 10.0
    surface_margin_mm: float | None = 20.0
    depth_window_px: int = 4
    depth_window_growth: int = 3
    box_depth_percentile: float = 50.0
    merge_radius_mm: float | None = 15.0
    ordering: str = "nearest"
    pickable_names: tuple[str, ...] = ("pickable",)
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not 0 <= self.near_mm < self.far_mm:
            raise ConfigError(f"need 0 <= near_mm < far_mm, got {self.near_mm}, {self.far_mm}")
        for name in ("conf", "iou", "keypoint_conf"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"PerceptionConfig.{name} must be in [0, 1]")
        for name in ("depth_percentile", "box_depth_percentile"):
            if not 0.0 <= getattr(self, name) <= 100.0:
                raise ConfigError(f"PerceptionConfig.{name} must be in [0, 100]")
        if not 1 <= self.depth_window_growth <= 3:
            raise ConfigError("PerceptionConfig.depth_window_growth must be 1, 2 or 3")
        if self.depth_window_px < 0 or (self.imgsz is not None and self.imgsz < 32):
            raise ConfigError("depth_window_px must be >= 0 and imgsz >= 32")
        from pickpoint.pipeline.ordering import STRATEGIES

        if self.ordering not in STRATEGIES:
            raise ConfigError(
                f"unknown ordering {self.ordering!r}; choose one of {sorted(STRATEGIES)}"
            )
        object.__setattr__(self, "pickable_names", tuple(self.pickable_names))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pickable_names"] = list(self.pickable_names)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PerceptionConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"unknown PerceptionConfig keys {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> PerceptionConfig:
        data = read_yaml(path, "config file") or {}
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from exc
