"""Options of seed 003's ``scm`` method (:mod:`pickpoint.pipeline.methods.scm`), checked."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pickpoint.errors import ConfigError
from pickpoint.pipeline.methods.base import options_from_mapping
from pickpoint.pipeline.methods.scm_grouping import GROUPING_METHODS, INITS
from pickpoint.pipeline.methods.scm_picking import SCANS

__all__ = ["SCMOptions"]


@dataclass(frozen=True)
class SCMOptions:
    """Settings of the seed 003 method (``PerceptionConfig.method_options``).

    Attributes:
        grouping: ``meanshift`` (seed 003 §4: best ARI, 0.768) or ``kmeans``.
        space: ``2d`` (the paper: fruit box centres, pixels) or ``3d`` (camera-frame metres).
        bandwidth_px: MeanShift bandwidth for 2D, pixels at ``bandwidth_ref_width_px``;
            ``None`` estimates it per frame. 40 is the middle of the 30-50 px range where
            §3.2 finds the ARI stable.
        bandwidth_ref_width_px: image width the pixel bandwidth refers to; it is scaled by
            ``width / bandwidth_ref_width_px`` (fruit spacing in pixels grows with resolution;
            the paper's width is not in our copy, 640 is our frames'); ``None``: no scaling.
        bandwidth_m: MeanShift bandwidth for 3D, metres (ours: the best of the 3D sweep on
            our synthetic orchard, docs/seed003.md; ``None`` estimates it).
        k, init: k-means settings (§3.2: k = 8 was best; centroid selection).
        min_conf: detection confidence threshold; ``None`` = ``PerceptionConfig.conf``.
        branch_model: branch segmenter checkpoint; ``None`` = the packaged
            :data:`BRANCH_WEIGHTS` when installed, else no segmentation; ``"off"`` = none.
        branch_class: class id of the branch in the segmenter's mask; ``None`` = the index of
            the name ``branch`` in the segmenter's ``names``, else 1.
        cut_depth_radius_px: half-size of the window of branch pixels whose depth (their 10th
            percentile, :func:`.scm_picking.cut_depth_m`) is the cut's (the shared stage's
            ``depth_window_px`` default, 4).
        cut_depth_max_offset_m: a cut depth farther than this from the median depth of the
            cluster's fruits (or none at all) is replaced by that median (the fork hangs a few
            cm above its fruit, at about their depth; a thin branch's reading is often the
            background's); attribute ``x_cut_depth_source`` 1 says so, 0 = the branch's own.
        max_gap_px: rows without branch pixels the picking-point scan climbs through once the
            branch was seen (``None``: any, :func:`.scm_picking.picking_point`).
        scan: ``tracked`` (default, :func:`.scm_picking.tracked_picking_point`: follows only
            the branches that reach the cluster; measured better on our scenes, docs/seed003.md)
            or ``paper`` (:func:`.scm_picking.picking_point`, §3.4 as written).
        max_width_px: the tracked scan stops at a run this wide (the carrier branch), pixels at
            ``bandwidth_ref_width_px`` (scaled like the bandwidth).
        priority: ``fruits`` (:func:`.scm_picking.harvest_priority`) or ``framework``
            (``PerceptionConfig.ordering`` alone) for :meth:`SCM.harvest_order`.
    """

    grouping: str = "meanshift"
    space: str = "2d"
    bandwidth_px: float | None = 40.0
    bandwidth_ref_width_px: int | None = 640
    bandwidth_m: float | None = 0.08
    k: int = 8
    init: str = "k-means++"
    min_conf: float | None = None
    branch_model: str | None = None
    branch_class: int | None = None
    cut_depth_radius_px: int = 4
    cut_depth_max_offset_m: float = 0.2
    max_gap_px: int | None = None
    scan: str = "tracked"
    max_width_px: float = 12.0
    priority: str = "fruits"

    def __post_init__(self) -> None:
        for name, allowed in (("grouping", GROUPING_METHODS), ("space", ("2d", "3d")),
                              ("init", INITS), ("priority", ("fruits", "framework")),
                              ("scan", SCANS)):  # fmt: skip
            if getattr(self, name) not in allowed:
                raise ConfigError(f"scm method option {name}: expected one of "
                                  f"{', '.join(allowed)}, got {getattr(self, name)!r}")  # fmt: skip

        def number(name: str, lo: float, hi: float, optional: bool, integer: bool) -> None:
            v = getattr(self, name)
            if v is None and optional:
                return
            kinds = int if integer else int | float
            ok = not isinstance(v, bool) and isinstance(v, kinds) and math.isfinite(v)
            if not ok or not lo <= v <= hi:
                what = "an integer" if integer else "a number"
                tail = " or null" if optional else ""
                raise ConfigError(f"scm method option {name}: expected {what} in [{lo}, {hi}]"
                                  f"{tail}, got {v!r}")  # fmt: skip

        number("bandwidth_px", 1e-3, 1e4, True, False)
        number("bandwidth_ref_width_px", 1, 100_000, True, True)
        number("bandwidth_m", 1e-4, 10.0, True, False)
        number("k", 1, 1000, False, True)
        number("min_conf", 0.0, 1.0, True, False)
        number("branch_class", 0, 255, True, True)
        number("cut_depth_radius_px", 0, 100, False, True)
        number("cut_depth_max_offset_m", 0.0, 10.0, False, False)
        number("max_gap_px", 0, 100_000, True, True)
        number("max_width_px", 1.0, 10_000.0, False, False)
        if self.branch_model is not None and not isinstance(self.branch_model, str):
            raise ConfigError(f"scm method option branch_model: expected a path, 'off' or null, "
                              f"got {self.branch_model!r}")  # fmt: skip

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None) -> SCMOptions:
        """From ``PerceptionConfig.method_options``; unknown keys name the known ones."""
        return options_from_mapping(cls, data, "scm")
