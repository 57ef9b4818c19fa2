"""Configuration of the harvest-perception pipeline, with defaults from the papers."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.files import read_yaml
from pickpoint.rgbd.encode import FAR_MM, NEAR_MM

__all__ = ["PerceptionConfig", "parse_method_options"]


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
            ``conf`` 0.4 was chosen for the best F1 of pickable bunches of the shipped
            StarBL-YOLO detector on a calibration set (generator seed 3). A checkpoint with a
            second look (the shipped one, docs/second-look.md) carries its own threshold,
            which replaces ``conf`` while the second look runs.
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
        method: the post-processing method (:mod:`pickpoint.pipeline.methods`), a registered
            name or ``module:Class``; ``None`` takes the one the model names (its YAML's
            ``method:``; ``starbl`` for one-keypoint pose models).
        method_options: settings of the method, a mapping checked by the method itself (e.g.
            :class:`pickpoint.pipeline.methods.ctd.CTDOptions` for ``ctd``: ``nms``,
            ``classness``, ``input_mode``...); ``None`` takes the method's defaults.
        backend: inference backend, ``"auto"`` (ONNX Runtime when installed, else PyTorch),
            ``"onnx"`` or ``"torch"`` (:mod:`pickpoint.pipeline.backends`; docs/backends.md;
            the default is measured in docs/benchmarks.md).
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
    method: str | None = None
    method_options: Mapping[str, Any] | None = None
    backend: str = "auto"

    def __post_init__(self) -> None:
        self._check_types()
        if not 0 <= self.near_mm < self.far_mm:
            raise ConfigError(
                f"PerceptionConfig: need 0 <= near_mm < far_mm, got {self.near_mm}, {self.far_mm}"
            )
        for name in ("conf", "iou", "keypoint_conf"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(
                    f"PerceptionConfig.{name} must be in [0, 1], got {getattr(self, name)}"
                )
        for name in ("depth_percentile", "box_depth_percentile"):
            if not 0.0 <= getattr(self, name) <= 100.0:
                raise ConfigError(
                    f"PerceptionConfig.{name} must be in [0, 100], got {getattr(self, name)}"
                )
        for name in ("surface_margin_mm", "merge_radius_mm"):
            if getattr(self, name) is not None and getattr(self, name) < 0:
                raise ConfigError(
                    f"PerceptionConfig.{name} must be >= 0 or null, got {getattr(self, name)}"
                )
        if not 1 <= self.depth_window_growth <= 3:
            raise ConfigError(
                "PerceptionConfig.depth_window_growth must be 1, 2 or 3, got "
                f"{self.depth_window_growth}"
            )
        if self.depth_window_px < 0:
            raise ConfigError(
                f"PerceptionConfig.depth_window_px must be >= 0, got {self.depth_window_px}"
            )
        if self.imgsz is not None and self.imgsz < 32:
            raise ConfigError(f"PerceptionConfig.imgsz must be >= 32 or null, got {self.imgsz}")
        from pickpoint.pipeline.backends import BACKENDS
        from pickpoint.pipeline.ordering import STRATEGIES

        if self.backend not in (*BACKENDS, "auto"):
            raise ConfigError(
                f"PerceptionConfig.backend: unknown inference backend {self.backend!r}; choose "
                f"one of {', '.join(('auto', *BACKENDS))}"
            )

        if self.ordering not in STRATEGIES:
            raise ConfigError(
                f"PerceptionConfig.ordering: unknown strategy {self.ordering!r}; choose one of "
                f"{sorted(STRATEGIES)}"
            )

    def _check_types(self) -> None:
        """Refuse wrong-typed values (a YAML ``near_mm: abc``, ``conf: [1]``, ``imgsz: 1.5``,
        ``true`` for a number) naming the field and the expected type; normalise the rest
        (numbers to ``float``, ``pickable_names`` to a tuple, an integer ``device`` to text)."""

        def fail(name: str, expected: str) -> ConfigError:
            value = getattr(self, name)
            return ConfigError(
                f"PerceptionConfig.{name} must be {expected}, got {_show(value)} "
                f"({type(value).__name__})"
            )

        def number(name: str, optional: bool = False) -> None:
            v = getattr(self, name)
            if optional and v is None:
                return
            expected = "a finite number" + (" or null" if optional else "")
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise fail(name, expected)
            try:
                f = float(v)
            except (OverflowError, ValueError):
                raise fail(name, expected) from None
            if not math.isfinite(f):
                raise fail(name, expected)
            object.__setattr__(self, name, f)

        def integer(name: str, optional: bool = False) -> None:
            v = getattr(self, name)
            if optional and v is None:
                return
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise fail(name, "an integer" + (" or null" if optional else ""))
            object.__setattr__(self, name, int(v))

        for name in ("near_mm", "far_mm", "conf", "iou", "keypoint_conf", "depth_percentile",
                     "box_depth_percentile"):  # fmt: skip
            number(name)
        for name in ("surface_margin_mm", "merge_radius_mm"):
            number(name, optional=True)
        integer("imgsz", optional=True)
        for name in ("depth_window_px", "depth_window_growth"):
            integer(name)
        if not isinstance(self.ordering, str):
            raise fail("ordering", "a strategy name (text)")
        if not isinstance(self.backend, str):
            raise fail("backend", "a backend name (text: auto, torch or onnx)")
        if self.method is not None and not isinstance(self.method, str):
            raise fail("method", "a method name (text) or null")
        opts = self.method_options
        if opts is not None:
            if not isinstance(opts, Mapping) or not all(isinstance(k, str) for k in opts):
                raise fail("method_options", "a mapping of option names to values, or null")
            object.__setattr__(self, "method_options", dict(opts))
        names = self.pickable_names
        if isinstance(names, str | bytes) or not isinstance(names, list | tuple):
            raise fail("pickable_names", "a list of class names")
        for i, v in enumerate(names):
            if not isinstance(v, str):
                raise ConfigError(
                    f"PerceptionConfig.pickable_names[{i}] must be a class name (text), got "
                    f"{_show(v)} ({type(v).__name__})"
                )
        object.__setattr__(self, "pickable_names", tuple(names))
        device = self.device
        if isinstance(device, numbers.Integral) and not isinstance(device, bool):
            object.__setattr__(self, "device", str(int(device)))  # YAML `device: 0`
        elif not isinstance(device, str):
            raise fail("device", 'a torch device name ("cpu", "0", "0,1", ...)')

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pickable_names"] = list(self.pickable_names)
        if self.method_options is not None:
            d["method_options"] = dict(self.method_options)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PerceptionConfig:
        """Build from a mapping of field names (e.g. parsed YAML); unknown keys and wrong-typed
        values raise :class:`ConfigError` naming the field."""
        if not isinstance(data, Mapping):
            raise ConfigError(
                "PerceptionConfig must be a mapping of field: value, got "
                f"{type(data).__name__} {_show(data)}"
            )
        known = {f.name for f in fields(cls)}
        unknown = [k for k in data if k not in known]
        if unknown:
            raise ConfigError(
                f"unknown PerceptionConfig keys {', '.join(sorted(_show(k) for k in unknown))}; "
                f"known: {', '.join(sorted(known))}"
            )
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path) -> PerceptionConfig:
        """Read a YAML (or JSON) file of :class:`PerceptionConfig` fields; errors name the file."""
        data = read_yaml(path, "config file")
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(
                f"{path}: a config file must be a mapping of PerceptionConfig fields "
                f"(near_mm: 300, ...), got a {type(data).__name__}"
            )
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None


def _show(value: Any, limit: int = 60) -> str:
    """Short ``repr`` for messages (a YAML value can be a long list)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_method_options(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` texts -> a mapping, each value read as YAML (``nms=cwd``, ``patch_px=128``,
    ``patch_scale=null``); a text without ``=`` is refused naming it."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--method-option {item!r}: expected KEY=VALUE, e.g. nms=cwd")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise ConfigError(f"--method-option {item!r}: the value is not valid YAML") from None
    return out
