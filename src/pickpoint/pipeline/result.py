"""``HarvestResult``: what the perception stack tells the robot about one frame (schema v2).

Modelled on ``supervision.KeyPoints`` / ``Detections``: one dataclass of typed, per-target NumPy
arrays, validated in ``__post_init__``, with adapters as class methods and a versioned JSON form
(:mod:`pickpoint.pipeline.result_json`, JSON Schema ``pickpoint/pipeline/schemas/
harvest_result-2.json``, :func:`json_schema`).

One result type carries what all four methods output: per target a class, a confidence, a box
and a set of *named points* (``cut`` for seed 000, ``grasp_1..3`` for seed 001's bisector grasp
points, ``branch`` for seed 003, ...), each with its pixel, confidence, depth and 3D position;
optional per-target *attributes* with units (:data:`ATTRIBUTE_UNITS`); per frame the counts
(e.g. unripe fruit for yield, seed 001), clusters (seed 003), targets dropped by the working-
distance filter and stage timings.

Conventions: image coordinates are continuous pixels with the origin at the top-left *corner*
of the image (as Ultralytics, COCO and supervision use; the centre of pixel (i, j) is
(i + 0.5, j + 0.5)); 3D points in metres; the camera optical frame has x right, y down,
z forward; ``points_xyz_base`` is ``T_base_camera @ points_xyz_camera``. NaN means "missing"
in every float field and is written ``null`` in JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import PickpointError, ShapeError
from pickpoint.pipeline import _result_checks as chk
from pickpoint.pipeline._result_checks import ATTRIBUTE_UNITS, EXTENSION_PREFIX
from pickpoint.pipeline.schemas import json_schema

__all__ = [
    "ATTRIBUTE_UNITS",
    "EXTENSION_PREFIX",
    "SCHEMA",
    "SCHEMA_V1",
    "HarvestResult",
    "UnknownPointError",
    "json_schema",
]

#: JSON schema identifier written by :meth:`HarvestResult.to_dict`; bump the number on any
#: incompatible change (and keep reading the older ones, migrated).
SCHEMA = "pickpoint.harvest_result/2"
#: The one-picking-point layout of the first release; :meth:`HarvestResult.from_dict` migrates it.
SCHEMA_V1 = "pickpoint.harvest_result/1"


class UnknownPointError(PickpointError, KeyError):
    """:meth:`HarvestResult.point` was asked for a name that is not in ``point_names``."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


@dataclass
class HarvestResult:
    """Harvest targets found in one frame: N targets, each with the same P named points.

    Per-target arrays:
        class_id: (N,) int64 model class ids; ``names`` maps them to text.
        confidence: (N,) float32 detection confidence in [0, 1].
        xyxy: (N, 4) float32 box, pixels.
        points_xy: (N, P, 2) float32 point ``k`` of each target, pixels; NaN where the target
            has no such point (e.g. non-pickable bunches have no cut point, seed 000 §2.1.3).
        points_conf: (N, P) float32 keypoint confidence in [0, 1]; NaN where missing.
        points_depth_m: (N, P) float32 robust depth at each point (seed 002 §2.2.4), metres;
            NaN without a valid reading. The primary column may hold the depth of the target's
            box where the point itself is missing (StarBL, as the v1 ``depth_m``).
        points_xyz_camera: (N, P, 3) float64 each point in the camera optical frame, metres.
        points_xyz_base: (N, P, 3) float64 the same points in the robot base frame, metres.
        distance_m: (N,) float32 camera-to-primary-point distance, metres (NaN).
        order: (N,) int64 harvest order 0, 1, ..., k-1 among the ordered targets; -1 for all
            others.

    Points and attributes:
        point_names: the P point names (unique; letters, digits and ``_``, starting with a
            letter), e.g. ``("cut",)`` for seed 000 or ``("cut", "grasp_1", "grasp_2",
            "grasp_3")``. primary_point: the point that ``distance_m``, ``order`` and the
            v1 properties (``pick_xy``, ``xyz_camera``, ...) refer to.
        attributes: name -> (N,) array (``x_`` extensions also (N, k)); the names, units and
            value ranges are those of :data:`ATTRIBUTE_UNITS` (``ripeness`` and ``cluster_id``
            int64 with -1 for none, ``diameter_m`` / ``gripper_opening_m`` / ``pickable_score``
            float32 with NaN for none, ``mask_rle`` an object array of COCO RLE dicts or
            ``None``). Any other name must start with ``x_`` (a user extension: int64 or
            float64, no declared unit); others are refused, so that a typo such as
            ``diameter`` for ``diameter_m`` fails loudly instead of travelling without a unit.
        ripeness_names: names of the ripeness stages, index = ``ripeness`` value (optional).

    Frame-level:
        names: class id -> name (when non-empty every ``class_id`` must be a key);
        pickable_ids: class ids that are pickable; frame_id, model, method (``starbl``,
        ``tmppd``, ``ctd``, ``scm`` or a registered method); image_size: (width, height);
        counts: name -> count for the frame (e.g. ``{"unripe": 3}``, seed 001 yield);
        clusters: ``[{"id": int, "members": [target indices], "xyz_base": [x, y, z]
        (optional), "xyz_camera": [x, y, z] (optional)}]`` (seed 003); when the
        ``cluster_id`` attribute is present it must agree with ``clusters``;
        dropped_out_of_range: targets removed by the working-distance filter;
        timings_ms: stage -> milliseconds.

    Raises:
        ShapeError: arrays of the wrong shape or row count, or values out of range, naming the
            field and the target index (and point name).

    Example:
        >>> r = HarvestResult.empty(names={0: "pickable", 1: "non-pickable"})
        >>> len(r), r.to_dict()["schema"], r.pick_xy.shape
        (0, 'pickpoint.harvest_result/2', (0, 2))
        >>> nan = float("nan")
        >>> r = HarvestResult(
        ...     class_id=[0], confidence=[0.9], xyxy=[[10, 10, 50, 80]],
        ...     points_xy=[[[30, 12], [nan, nan]]], points_conf=[[0.95, nan]],
        ...     points_depth_m=[[0.55, nan]], points_xyz_camera=[[[0.1, -0.2, 0.55], [nan] * 3]],
        ...     points_xyz_base=[[[0.5, 0.1, 1.0], [nan] * 3]], distance_m=[0.59], order=[0],
        ...     point_names=("cut", "grasp_1"), attributes={"diameter_m": [0.021]},
        ...     names={0: "pickable"})
        >>> r.pick_xy.tolist(), r.point("grasp_1")["xy"].tolist()
        ([[30.0, 12.0]], [[nan, nan]])
    """

    class_id: np.ndarray
    confidence: np.ndarray
    xyxy: np.ndarray
    points_xy: np.ndarray
    points_conf: np.ndarray
    points_depth_m: np.ndarray
    points_xyz_camera: np.ndarray
    points_xyz_base: np.ndarray
    distance_m: np.ndarray
    order: np.ndarray
    point_names: tuple[str, ...] = ("cut",)
    primary_point: str = "cut"
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    names: dict[int, str] = field(default_factory=dict)
    pickable_ids: tuple[int, ...] = (0,)
    frame_id: str = ""
    model: str = ""
    method: str = "starbl"
    image_size: tuple[int, int] = (0, 0)
    counts: dict[str, int] = field(default_factory=dict)
    clusters: list[dict[str, Any]] = field(default_factory=list)
    dropped_out_of_range: int = 0
    timings_ms: dict[str, float] = field(default_factory=dict)
    ripeness_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self.point_names = chk.point_names(self.point_names)
        if not isinstance(self.primary_point, str) or self.primary_point not in self.point_names:
            raise ShapeError(
                f"HarvestResult.primary_point {self.primary_point!r} is not one of point_names "
                f"{list(self.point_names)}"
            )
        p = len(self.point_names)
        n = None
        for name, (tail, dtype) in chk.ARRAY_FIELDS.items():
            tail = (p, *tail[1:]) if tail[:1] == (-1,) else tail
            arr = chk.array(name, getattr(self, name), dtype, tail)
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ShapeError(
                    f"HarvestResult.{name} has {arr.shape[0]} rows, expected {n} (class_id)"
                )
            setattr(self, name, arr)
        for attr in ("frame_id", "model", "method"):
            if not isinstance(getattr(self, attr), str):
                raise ShapeError(
                    f"HarvestResult.{attr} must be a string, got {chk.show(getattr(self, attr))}"
                )
        self.names = chk.class_names(self.names)
        self.pickable_ids = tuple(
            chk.integer(f"pickable_ids[{k}]", c, 0) for k, c in enumerate(self.pickable_ids)
        )
        if len(self.image_size) != 2:
            raise ShapeError(f"HarvestResult.image_size must be (width, height), got "
                             f"{chk.show(self.image_size)}")  # fmt: skip
        self.image_size = (chk.integer("image_size[0]", self.image_size[0], 0),
                           chk.integer("image_size[1]", self.image_size[1], 0))  # fmt: skip
        self.dropped_out_of_range = chk.integer(
            "dropped_out_of_range", self.dropped_out_of_range, 0
        )
        self.counts = chk.counts(self.counts)
        self.timings_ms = chk.timings(self.timings_ms)
        self.ripeness_names = chk.text_tuple("ripeness_names", self.ripeness_names)
        chk.target_values(self)
        self.attributes = chk.attributes(self.attributes, n, self.ripeness_names, self.image_size)
        self.clusters = chk.clusters(self.clusters, n, self.attributes.get("cluster_id"))

    def __len__(self) -> int:
        return int(self.class_id.shape[0])

    # ---- construction ---------------------------------------------------------------------
    @classmethod
    def empty(
        cls, point_names: tuple[str, ...] = ("cut",), primary_point: str = "cut", **frame_fields
    ) -> HarvestResult:
        """A result with no targets (a valid answer, not an error).

        Example:
            >>> HarvestResult.empty(("cut", "grasp_1")).points_xy.shape
            (0, 2, 2)
        """
        p = len(tuple(point_names))
        arrays = {
            name: np.zeros((0, *((p, *tail[1:]) if tail[:1] == (-1,) else tail)), dtype)
            for name, (tail, dtype) in chk.ARRAY_FIELDS.items()
        }
        return cls(**arrays, point_names=point_names, primary_point=primary_point, **frame_fields)

    @classmethod
    def from_single_point(
        cls,
        class_id: Any,
        confidence: Any,
        xyxy: Any,
        pick_xy: Any,
        pick_confidence: Any,
        depth_m: Any,
        xyz_camera: Any,
        xyz_base: Any,
        distance_m: Any,
        order: Any,
        point_name: str = "cut",
        **frame_fields: Any,
    ) -> HarvestResult:
        """A one-point result from the v1 columns (``pick_xy`` (N, 2), ``pick_confidence``
        (N,), ``depth_m`` (N,), ``xyz_camera`` / ``xyz_base`` (N, 3)); the point is called
        ``point_name`` and is the primary point.

        Example:
            >>> r = HarvestResult.from_single_point([0], [0.9], [[0, 0, 9, 9]], [[4, 1]], [0.8],
            ...     [0.5], [[0, 0, 0.5]], [[0, 0, 0.5]], [0.5], [0])
            >>> r.point_names, r.points_xy.shape
            (('cut',), (1, 1, 2))
        """
        return cls(
            class_id, confidence, xyxy,
            chk.add_point_axis(pick_xy, 2), chk.add_point_axis(pick_confidence, 0),
            chk.add_point_axis(depth_m, 0), chk.add_point_axis(xyz_camera, 3),
            chk.add_point_axis(xyz_base, 3), distance_m, order,
            point_names=(point_name,), primary_point=point_name, **frame_fields,
        )  # fmt: skip

    # ---- views ----------------------------------------------------------------------------
    @property
    def primary_index(self) -> int:
        """Index of :attr:`primary_point` in :attr:`point_names`."""
        return self.point_names.index(self.primary_point)

    def _column(self, arr: np.ndarray, k: int) -> np.ndarray:
        view = arr[:, k]
        view.flags.writeable = False
        return view

    def point(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of one named point (read-only views): ``xy`` (N, 2), ``confidence``
        (N,), ``depth_m`` (N,), ``xyz_camera`` (N, 3), ``xyz_base`` (N, 3).

        Raises:
            UnknownPointError: ``name`` is not one of :attr:`point_names`.
        """
        if name not in self.point_names:
            raise UnknownPointError(
                f"HarvestResult has no point {name!r}; its points are {list(self.point_names)}"
            )
        k = self.point_names.index(name)
        return {
            "xy": self._column(self.points_xy, k),
            "confidence": self._column(self.points_conf, k),
            "depth_m": self._column(self.points_depth_m, k),
            "xyz_camera": self._column(self.points_xyz_camera, k),
            "xyz_base": self._column(self.points_xyz_base, k),
        }

    @property
    def pick_xy(self) -> np.ndarray:
        """(N, 2) float32 pixels of the primary point (read-only view; v1 ``pick_xy``)."""
        return self._column(self.points_xy, self.primary_index)

    @property
    def pick_confidence(self) -> np.ndarray:
        """(N,) float32 confidence of the primary point (read-only view)."""
        return self._column(self.points_conf, self.primary_index)

    @property
    def depth_m(self) -> np.ndarray:
        """(N,) float32 robust depth of the primary point, metres (read-only view)."""
        return self._column(self.points_depth_m, self.primary_index)

    @property
    def xyz_camera(self) -> np.ndarray:
        """(N, 3) float64 primary point in the camera optical frame, metres (read-only view)."""
        return self._column(self.points_xyz_camera, self.primary_index)

    @property
    def xyz_base(self) -> np.ndarray:
        """(N, 3) float64 primary point in the robot base frame, metres (read-only view)."""
        return self._column(self.points_xyz_base, self.primary_index)

    @property
    def pickable(self) -> np.ndarray:
        """(N,) bool, True for targets of a pickable class."""
        return np.isin(self.class_id, self.pickable_ids)

    @property
    def harvest_sequence(self) -> np.ndarray:
        """Indices of the targets in harvest order (first to pick first)."""
        idx = np.flatnonzero(self.order >= 0)
        return idx[np.argsort(self.order[idx])]

    def class_names(self) -> list[str]:
        return [self.names.get(int(c), str(int(c))) for c in self.class_id]

    # ---- JSON ---------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``pickpoint.harvest_result/2`` document (see :mod:`.result_json`); every
        non-finite number (NaN, inf) becomes ``null``, so the document is strict JSON."""
        from pickpoint.pipeline import result_json

        return result_json.to_dict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HarvestResult:
        """Inverse of :meth:`to_dict`, validating the document on the way; also reads
        ``pickpoint.harvest_result/1`` documents (migrated: the picking point becomes point
        ``cut``, method ``starbl``). Other schema versions and every defect are refused with a
        :class:`~pickpoint.errors.FileFormatError` naming the field and target index (see
        :func:`pickpoint.pipeline.result_json.from_dict`)."""
        from pickpoint.pipeline import result_json

        return result_json.from_dict(cls, data)

    def to_json(self, path: str | Path | None = None, indent: int | None = 2) -> str:
        """The :meth:`to_dict` document as strict JSON text (written to ``path`` if given)."""
        from pickpoint.pipeline import result_json

        return result_json.to_json(self, path, indent)

    @classmethod
    def from_json(cls, text_or_path: str | Path) -> HarvestResult:
        """Read a result from JSON text (a ``str`` starting with ``{``) or a file path.

        Non-standard JSON (``NaN``, ``Infinity``) and every defect :meth:`from_dict` refuses
        raise :class:`~pickpoint.errors.FileFormatError` naming the file.
        """
        from pickpoint.pipeline import result_json

        return result_json.from_json(cls, text_or_path)

    # ---- adapters ------------------------------------------------------------------------
    def to_supervision(self):
        """``(supervision.Detections, supervision.KeyPoints)``; needs the package supervision.

        The keypoints are all P named points in :attr:`point_names` order: ``xy`` (N, P, 2),
        ``confidence`` (N, P); NaN where a target has no such point. Numeric attributes go into
        ``Detections.data`` beside ``class_name`` and ``order``.
        """
        try:
            import supervision as sv
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise ImportError("to_supervision() needs the optional package 'supervision'") from exc
        data: dict[str, Any] = {"class_name": np.array(self.class_names()), "order": self.order}
        data.update({k: v for k, v in self.attributes.items() if v.dtype != object})
        det = sv.Detections(
            xyxy=self.xyxy.astype(np.float32),
            confidence=self.confidence,
            class_id=self.class_id.astype(int),
            data=data,
        )
        import inspect

        conf = self.points_conf.astype(np.float32)
        # supervision 0.29 renamed KeyPoints' `confidence` to `keypoint_confidence`
        key = (
            "keypoint_confidence"
            if "keypoint_confidence" in inspect.signature(sv.KeyPoints).parameters
            else "confidence"
        )
        kp = sv.KeyPoints(
            xy=self.points_xy.astype(np.float32), class_id=self.class_id.astype(int), **{key: conf}
        )
        return det, kp
