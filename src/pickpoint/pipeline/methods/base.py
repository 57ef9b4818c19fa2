"""The method interface: one per seed, from the network's raw output to targets with named points.

A *method* is the per-seed recipe between the network and the shared 3D stage of
:class:`pickpoint.pipeline.HarvestPerception` (docs/decisions.md, "Methods"):

    frame -> encoding (declared by the model) -> model -> **method.postprocess** -> shared 3D
    (robust depth at every named point, back-projection, hand-eye, distance filter, order)

A method declares the names of the points it produces (``point_names``; ``primary_point`` is the
one the robot acts on: the distance filter, duplicates and the harvest order use it) and turns
Ultralytics ``Results`` into a :class:`MethodOutput`. Everything after that is shared.

Methods register by name (:func:`register_method`); a model says which method it belongs to by
the key ``method:`` of its YAML (carried in every checkpoint), ``PerceptionConfig.method`` or
``--method`` override it, and ``module:Class`` names a method defined outside pickpoint (it is
imported and registered on first use), e.g. ``--method mylab.methods:CentrePoint``.
"""

from __future__ import annotations

import functools
import importlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from pickpoint.errors import ConfigError, ShapeError

if TYPE_CHECKING:
    from pickpoint.pipeline.config import PerceptionConfig

__all__ = [
    "FrameInputs",
    "METHODS",
    "Method",
    "MethodOutput",
    "get_method",
    "method_for_model",
    "method_names",
    "options_from_mapping",
    "register_method",
]


@dataclass(frozen=True)
class FrameInputs:
    """What the driver knows of a frame besides the network input, for methods that need it
    (``Method.needs_frame``): ``color`` (H, W, 3) uint8 RGB, ``depth_mm`` (H, W) uint16
    registered to colour (None without depth), ``rig`` (None without calibration)."""

    color: np.ndarray | None
    depth_mm: np.ndarray | None
    rig: Any = None


@dataclass
class MethodOutput:
    """What a method hands to the shared 3D stage, for N detections and P named points.

    Attributes:
        class_id: (N,) int64. confidence: (N,) float32. xyxy: (N, 4) float32 pixels,
            corner origin.
        points_xy: (N, P, 2) float32 pixels, corner origin, NaN where a target has no such
            point (e.g. a non-pickable bunch has no cutting point, seed 000 §2.1.3).
        points_conf: (N, P) float32 point confidence, NaN where missing.
        attributes: per-target extras (``HarvestResult`` attribute names), each (N,) or (N, k).
        counts: per-frame counts (e.g. unripe fruit for yield), str -> int.
        clusters: per-frame groups of detection indices, ``{"id": int, "members": [...]}``.
        points_depth_m: (N, P) float32 depth of each point measured by the method itself (e.g.
            a fruit's centre behind its surface, seed 002); NaN (or ``None`` for all) lets the
            shared 3D stage measure the depth at the point.
        actionable: (N,) bool, targets the robot may act on now (e.g. only fully exposed
            fruit, seed 002 §2.4); ``None`` = every pickable target. Others are reported but
            get no place in the harvest order.
    """

    class_id: np.ndarray
    confidence: np.ndarray
    xyxy: np.ndarray
    points_xy: np.ndarray
    points_conf: np.ndarray
    attributes: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    clusters: list[dict[str, Any]] = field(default_factory=list)
    points_depth_m: np.ndarray | None = None
    actionable: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.class_id = np.asarray(self.class_id, np.int64).reshape(-1)
        n = self.class_id.shape[0]
        self.confidence = np.asarray(self.confidence, np.float32).reshape(n)
        self.xyxy = np.asarray(self.xyxy, np.float32).reshape(n, 4)
        self.points_xy = np.asarray(self.points_xy, np.float32)
        self.points_conf = np.asarray(self.points_conf, np.float32)
        p = self.points_xy.shape[1] if self.points_xy.ndim == 3 else -1
        if self.points_xy.shape != (n, p, 2) or self.points_conf.shape != (n, p):
            raise ShapeError(
                f"MethodOutput: points_xy must be (N, P, 2) and points_conf (N, P) with N = {n}, "
                f"got {self.points_xy.shape} and {self.points_conf.shape}"
            )
        if self.points_depth_m is not None:
            self.points_depth_m = np.asarray(self.points_depth_m, np.float32)
            if self.points_depth_m.shape != (n, p):
                raise ShapeError(
                    f"MethodOutput: points_depth_m must be (N, P) = ({n}, {p}), got "
                    f"{self.points_depth_m.shape}"
                )
        if self.actionable is not None:
            self.actionable = np.asarray(self.actionable, bool).reshape(-1)
            if self.actionable.shape != (n,):
                raise ShapeError(
                    f"MethodOutput: actionable must be (N,) = ({n},), got {self.actionable.shape}"
                )

    @classmethod
    def empty(cls, num_points: int) -> MethodOutput:
        """No detections."""
        return cls(
            np.zeros(0, np.int64),
            np.zeros(0, np.float32),
            np.zeros((0, 4), np.float32),
            np.zeros((0, num_points, 2), np.float32),
            np.zeros((0, num_points), np.float32),
        )

    def select(self, keep: np.ndarray) -> MethodOutput:
        """The detections where ``keep`` (N,) bool is True (counts and clusters unchanged)."""
        return MethodOutput(
            self.class_id[keep],
            self.confidence[keep],
            self.xyxy[keep],
            self.points_xy[keep],
            self.points_conf[keep],
            {k: np.asarray(v)[keep] for k, v in self.attributes.items()},
            dict(self.counts),
            list(self.clusters),
            None if self.points_depth_m is None else self.points_depth_m[keep],
            None if self.actionable is None else self.actionable[keep],
        )


def options_from_mapping(cls: type, data: Any, method: str) -> Any:
    """An options dataclass ``cls`` of ``method`` from ``PerceptionConfig.method_options``
    (``None`` = the defaults); unknown keys are refused with the known ones named."""
    from dataclasses import fields

    data = dict(data or {})
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(
            f"unknown {method} method options {', '.join(unknown)}; known: "
            f"{', '.join(sorted(known))}"
        )
    return cls(**data)


class Method(ABC):
    """One seed's post-processing. Subclass, set the class attributes, implement the hooks.

    Class attributes:
        name: registry name (``"starbl"``).
        point_names: the named points each target may carry, e.g. ``("cut",)``.
        primary_point: the point the robot acts on (must be in ``point_names``).
        task: the Ultralytics task the method expects (``"pose"`` or ``"detect"``).
        cites: the seed sections implemented, for docs and errors.
        needs_frame: when True, ``predict`` and ``postprocess`` also get the frame's colour,
            depth and rig as a :class:`FrameInputs` (keyword ``frame``).
        options_cls: the options dataclass read from ``PerceptionConfig.method_options`` into
            ``self.options`` (again at each :meth:`reconfigure`); ``None``: no options.
        threshold_option: the option holding the threshold of the final targets
            (``"min_score"``), ``None`` when only ``PerceptionConfig.conf`` is;
            :meth:`operating_point` says which applies (docs/serve.md, "Settings").

    Args:
        config: the pipeline's :class:`~pickpoint.pipeline.PerceptionConfig`.
        names: the model's class names (id -> name).
    """

    name: ClassVar[str]
    point_names: ClassVar[tuple[str, ...]]
    primary_point: ClassVar[str]
    task: ClassVar[str] = "pose"
    cites: ClassVar[str] = ""
    needs_frame: ClassVar[bool] = False
    options_cls: ClassVar[type | None] = None
    threshold_option: ClassVar[str | None] = None

    def __init__(self, config: PerceptionConfig, names: dict[int, str]) -> None:
        self.config = config
        self.names = dict(names)
        #: the ``method_options`` the checked model carries (its YAML's), and whose they are
        self._carried: dict[str, Any] = {}
        self._carried_from = ""
        if self.options_cls is not None:
            self.options = self._parse_options(config)

    def _parse_options(self, config: PerceptionConfig) -> Any:
        """``options_cls`` from ``config.method_options`` over the options the model carries
        (the config's values win); refused values raise the messages of
        :func:`options_from_mapping` and of :meth:`carried_options`."""
        cls, carried = self.options_cls, getattr(self, "_carried", None)
        given = dict(getattr(config, "method_options", None) or {})
        options = options_from_mapping(cls, given, self.name)
        if not carried:
            return options
        return self._merged(cls, carried, given, getattr(self, "_carried_from", ""))

    def _merged(self, cls: type, carried: dict, given: dict, model_name: str) -> Any:
        """``cls`` from a model's carried ``method_options`` under the config's ``given`` ones
        (the config's values win); refused with the model's name in the message."""
        try:
            return options_from_mapping(cls, {**carried, **given}, self.name)
        except ConfigError as exc:
            raise ConfigError(f"{model_name}: method_options of the model: {exc}") from None

    def reconfigure(self, config: PerceptionConfig) -> None:
        """Run with ``config`` from now on: set :attr:`config` and read ``self.options`` again
        from its ``method_options``, over the operating point the model carries (as
        :meth:`check_model` did). All or nothing: a refused option raises
        :class:`~pickpoint.errors.ConfigError` (the message a constructor gives) and leaves
        the method as it was. The service swaps settings per call with it (docs/serve.md).
        Facts computed once (``pickable_ids``) and models an option names (scm's
        ``branch_model``, loaded on first use) are not redone."""
        options = self._parse_options(config) if self.options_cls is not None else None
        self.config = config
        if options is not None:
            self.options = options

    def operating_point(self, config: PerceptionConfig | None = None) -> tuple[float, str]:
        """The threshold applied to the final targets (a score in [0, 1]) and where it comes
        from: ``"model"`` (the model's own calibrated value: carried in its YAML's
        ``method_options``, or a second look's stored ``min_score``), ``"method_options"``
        (the config's ``method_options`` set :attr:`threshold_option`) or ``"conf"``
        (``PerceptionConfig.conf``).

        Args:
            config: the settings to answer for (options read as :meth:`reconfigure` would,
                nothing changed); ``None``: the method's own :attr:`config`.
        """
        if config is None:
            config, options = self.config, getattr(self, "options", None)
        else:
            options = self._parse_options(config) if self.options_cls is not None else None
        return self._operating_point(config, options)

    def _operating_point(self, config: PerceptionConfig, options: Any) -> tuple[float, str]:
        """:meth:`operating_point` for ``config`` and its parsed ``options``: the option
        :attr:`threshold_option` when set (by the config, else by the model), else ``conf``."""
        name = self.threshold_option
        value = None if name is None or options is None else getattr(options, name, None)
        if value is None:
            return float(config.conf), "conf"
        given = getattr(config, "method_options", None) or {}
        return float(value), ("method_options" if given.get(name) is not None else "model")

    @functools.cached_property
    def pickable_ids(self) -> tuple[int, ...]:
        """Class ids of pickable targets (``config.pickable_names``, checked against names);
        computed once per method object (``postprocess`` reads it every frame)."""
        unknown = set(self.config.pickable_names) - set(self.names.values())
        if unknown:
            raise ConfigError(
                f"pickable_names {sorted(unknown)} are not classes of the model "
                f"({sorted(self.names.values())})"
            )
        return tuple(k for k, v in self.names.items() if v in self.config.pickable_names)

    def check_model(self, model: Any, model_name: str) -> None:
        """Refuse a model this method cannot read (wrong task, too few keypoints...)."""
        task = getattr(model, "task", None)
        if task is not None and task != self.task:
            raise ConfigError(
                f"method {self.name!r} ({self.cites}) needs a {self.task!r} model; "
                f"{model_name} is a {task!r} model"
            )

    def carried_options(self, model: Any, model_name: str, options_cls: type) -> Any | None:
        """The method's options with a trained model's operating point: the YAML's
        ``method_options`` (written by the operating-point scripts) as defaults under
        ``PerceptionConfig.method_options``; ``None`` when the model carries none."""
        yaml = getattr(getattr(model, "model", model), "yaml", None)
        carried = yaml.get("method_options") if isinstance(yaml, dict) else None
        if not (isinstance(carried, dict) and carried):
            return None
        if options_cls is self.options_cls:  # kept for :meth:`reconfigure`
            self._carried, self._carried_from = dict(carried), model_name
        given = dict(getattr(self.config, "method_options", None) or {})
        return self._merged(options_cls, dict(carried), given, model_name)

    def predict(self, model: Any, x: np.ndarray, imgsz: int) -> Any:
        """Run the network on the encoded input (one Ultralytics ``Results``). Methods that run
        the detector differently (e.g. on ROI patches) override this."""
        cfg = self.config
        return model.predict(
            x, imgsz=imgsz, conf=cfg.conf, iou=cfg.iou, device=cfg.device, verbose=False
        )[0]

    @property
    def batches(self) -> bool:
        """Whether :meth:`predict_batch` runs several frames in one network call: methods that
        keep the default :meth:`predict` and need nothing of the frame but the network input
        (seed 000); the others run frame by frame."""
        return type(self).predict is Method.predict and not self.needs_frame

    def predict_batch(self, model: Any, xs: list[np.ndarray], imgsz: int) -> list[Any]:
        """:meth:`predict` for several encoded inputs, as one batch (Ultralytics letterboxes
        them to one size); one ``Results`` per input. Only called when :attr:`batches`."""
        cfg = self.config
        res = model.predict(
            xs, imgsz=imgsz, conf=cfg.conf, iou=cfg.iou, device=cfg.device, verbose=False
        )
        return list(res)

    def final_counts(self, kept: MethodOutput) -> dict[str, int]:
        """The frame's counts for the result, given the targets the shared 3D stage kept (after
        the working-distance filter and duplicate removal); default: the method's own counts.
        Methods that count targets (seed 001's yield) recount the kept ones here."""
        return dict(kept.counts)

    def harvest_order(
        self, kept: MethodOutput, candidates: np.ndarray, xyz_camera: np.ndarray
    ) -> np.ndarray | None:
        """The method's own harvest order of the kept targets, or ``None`` (default) for
        ``PerceptionConfig.ordering``. ``candidates`` (N,) bool: pickable, actionable targets
        with a finite primary point; ``xyz_camera`` (N, 3) their primary points, metres.
        Returns (N,) int64 ranks 0..k-1 over the candidates, -1 elsewhere (seed 003 orders
        clusters by their fruit count, :mod:`pickpoint.pipeline.methods.scm`)."""
        return None

    @abstractmethod
    def postprocess(self, pred: Any) -> MethodOutput:
        """Ultralytics ``Results`` -> :class:`MethodOutput` (pixels, before any depth)."""


#: Registered methods, name -> class.
METHODS: dict[str, type[Method]] = {}


def register_method(cls: type[Method]) -> type[Method]:
    """Register a :class:`Method` subclass under ``cls.name`` (usable as a class decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Method)):
        raise ConfigError(f"{cls!r} is not a pickpoint Method subclass")
    names = getattr(cls, "point_names", None)
    if not names or len(set(names)) != len(names) or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"method {cls.__name__}: point_names must be unique strings, got {names}")
    if getattr(cls, "primary_point", None) not in names:
        raise ConfigError(
            f"method {cls.__name__}: primary_point {getattr(cls, 'primary_point', None)!r} "
            f"is not one of {names}"
        )
    METHODS[cls.name] = cls
    return cls


def method_names() -> list[str]:
    """Names of the registered methods."""
    return sorted(METHODS)


def get_method(name: str) -> type[Method]:
    """The method class of ``name``: a registered name or ``module:Class`` (imported)."""
    if name in METHODS:
        return METHODS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(
                f"method {name!r}: cannot import {attr} from {module} ({exc})"
            ) from None
        register_method(cls)
        return cls
    raise ConfigError(
        f"unknown method {name!r}; registered: {method_names()} (or give module:Class)"
    )


def method_for_model(model: Any) -> str:
    """The method a model belongs to: its YAML's ``method:``, else ``starbl`` for a pose model
    with one keypoint (every seed 000 checkpoint made before methods existed)."""
    net = getattr(model, "model", model)
    yaml = getattr(net, "yaml", None)
    if isinstance(yaml, dict) and isinstance(yaml.get("method"), str):
        return yaml["method"]
    kpt = getattr(net, "kpt_shape", None)
    if kpt is None and isinstance(yaml, dict):
        kpt = yaml.get("kpt_shape")
    if getattr(model, "task", None) == "pose" and kpt is not None and int(kpt[0]) == 1:
        return "starbl"
    raise ConfigError(
        "the model names no method (YAML key 'method') and is not a one-keypoint pose model; "
        f"choose one with --method / PerceptionConfig.method ({method_names()})"
    )
