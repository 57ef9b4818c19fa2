"""Evaluate the obstacle monitor on generated aisle frames (seed 002 §2.2.1's drop test).

Each frame is an independent random aisle (:func:`~pickpoint.robot.obstacles.render_aisle`)
and the monitor is reset before it, so the command is the frame's own (hysteresis is tested on
sequences in ``tests/robot/test_obstacle_monitor.py``). Truth definitions (docs/obstacles.md):

- An object *must be detected* when its expected zone is red, yellow or green (>= 2 cm, any
  part in the corridor, nearest point within range) and it is not occluded (>= half of its
  pixels visible). Occluded objects are counted, not scored.
- A detection *belongs* to the object holding most of its pixels (truth labels), if that is at
  least 30% of them; otherwise it is a false detection. An object is *detected* by a counted
  detection that it owns or that covers at least max(2, 20%) of its visible pixels; its detected
  zone is the most severe among those detections. When that detection also covers a nearer
  object expected in its (more severe) zone, the two are merged in one component and the
  object counts as in zone (``merged``, reported).
- Sub-2 cm objects (drawn below 1.6 cm) *trigger* a stop/slow when they own a counted
  detection in the red/yellow zone.
- Objects reaching into the corridor, or missing it, by less than 1 cm (``EDGE_BAND_M``,
  about 3 pixels at 2 m) are *edge* objects: in or out is below what the sensor resolves, so
  either answer is accepted; they are counted separately and not scored.
- The truth command of a frame is the most severe expected zone among its visible objects
  (red -> stop, yellow -> slow, otherwise go).

Bars of seed 002 §2.2.1 checked here: every object >= 2 cm within 2 m (red/yellow) detected in
its zone, and no object < 2 cm triggering a stop. Latency is reported, never asserted.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any

import cv2
import numpy as np

from pickpoint.robot.obstacles.aisle_scene import render_aisle
from pickpoint.robot.obstacles.config import ObstacleConfig, tof30_intrinsics
from pickpoint.robot.obstacles.monitor import ObstacleMonitor

__all__ = ["ObstacleReport", "evaluate_monitor"]

ZONES = ("red", "yellow", "green")
EDGE_BAND_M = 0.01  #: objects reaching into / missing the corridor by less than this: "edge"
_SEV = {"red": 2, "yellow": 1, "green": 0}


@dataclass
class ObstacleReport:
    """Counts over ``n_frames`` generated frames (module docstring for the definitions).

    Attributes:
        zones: per expected zone: ``total``, ``in_zone``, ``missed`` and ``wrong`` (detected
            zone -> count).
        occluded: objects that would be scored but are occluded (excluded).
        merged: scored objects seen in the more severe zone of a nearer object merged with
            them in one detection (counted as in zone: the detection's zone is right).
        small_total, small_stop, small_slow: sub-2 cm objects in the corridor within range,
            and how many triggered a stop / a slow.
        edge_total, edge_triggered: >= 2 cm objects within ``EDGE_BAND_M`` of the corridor edge
            (inside or outside by less than 1 cm: either answer is right), and how many
            triggered stop/slow.
        outside_total, outside_triggered: >= 2 cm objects outside the corridor or beyond range,
            and how many owned a counted red/yellow detection.
        false_detections: counted detections owned by no object, by zone.
        frames_wrong: frames whose command differs from the truth command (an edge object
            may count or not);
            ``wrong_commands`` "truth->got" -> count.
        latency_ms: median and p95 of the per-frame decision latency (ms), this machine.
        failures: the scored objects that were missed or in a wrong zone (for inspection).
    """

    n_frames: int
    seed: int
    zones: dict[str, dict[str, Any]] = field(default_factory=dict)
    occluded: int = 0
    merged: int = 0
    small_total: int = 0
    small_stop: int = 0
    small_slow: int = 0
    edge_total: int = 0
    edge_triggered: int = 0
    outside_total: int = 0
    outside_triggered: int = 0
    false_detections: dict[str, int] = field(default_factory=dict)
    frames_wrong: int = 0
    wrong_commands: dict[str, int] = field(default_factory=dict)
    blind_frames: int = 0
    latency_ms: dict[str, float] = field(default_factory=dict)
    failures: list[dict[str, Any]] = field(default_factory=list)

    @property
    def must_detect_errors(self) -> int:
        """Red/yellow objects (>= 2 cm within 2 m) missed or detected in a wrong zone."""
        return sum(
            self.zones[z]["missed"] + sum(self.zones[z]["wrong"].values())
            for z in ("red", "yellow")
        )

    @property
    def bars(self) -> dict[str, bool]:
        """The seed 002 §2.2.1 bars: >= 2 cm within 2 m detected in zone; no sub-2 cm stop."""
        return {
            "every >= 2 cm object within 2 m detected in its zone": self.must_detect_errors == 0,
            "no < 2 cm object triggers a stop": self.small_stop == 0,
        }

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["must_detect_errors"] = self.must_detect_errors
        out["bars"] = self.bars
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def to_markdown(self) -> str:
        """A report section: per-zone table, sub-2 cm and false detections, commands, latency."""
        lines = [
            f"Frames: {self.n_frames} generated aisles (seed {self.seed}); "
            f"occluded objects excluded: {self.occluded}; merged with a nearer object: "
            f"{self.merged}; blind frames: {self.blind_frames}.",
            "",
            "| expected zone | objects | detected in zone | wrong zone | missed |",
            "|---|---|---|---|---|",
        ]
        for z in ZONES:
            row = self.zones[z]
            wrong = ", ".join(f"{k}: {v}" for k, v in sorted(row["wrong"].items())) or "0"
            lines.append(f"| {z} | {row['total']} | {row['in_zone']} | {wrong} | {row['missed']} |")
        fd = ", ".join(f"{k}: {v}" for k, v in sorted(self.false_detections.items())) or "0"
        wc = ", ".join(f"{k}: {v}" for k, v in sorted(self.wrong_commands.items())) or "none"
        lines += [
            "",
            f"- Sub-2 cm objects in the corridor within range: {self.small_total}; triggered a "
            f"stop: {self.small_stop}, a slow: {self.small_slow}.",
            f"- >= 2 cm objects within 1 cm of the corridor edge (either answer accepted): "
            f"{self.edge_total}; triggered stop/slow: {self.edge_triggered}.",
            f"- >= 2 cm objects outside the corridor or beyond range: {self.outside_total}; "
            f"triggered stop/slow: {self.outside_triggered}.",
            f"- False detections (owned by no object) by zone: {fd}.",
            f"- Frames with a wrong command: {self.frames_wrong} / {self.n_frames} ({wc}).",
            f"- Decision latency: median {self.latency_ms.get('median', float('nan')):.1f} ms, "
            f"p95 {self.latency_ms.get('p95', float('nan')):.1f} ms (this machine; reported, "
            "not asserted).",
            "",
        ]
        for name, ok in self.bars.items():
            lines.append(f"- Bar: {name}: **{'pass' if ok else 'FAIL'}**")
        return "\n".join(lines)


def _owners(det_labels: np.ndarray, truth_labels: np.ndarray, dets, n_obj: int):
    """Per detection: its overlap (n_obj,) with each object's visible pixels, and its owner:
    the object whose silhouette dilated by 2 px (the flying pixels at its edges) holds most
    of the detection's pixels, if at least 30% of them; -1 otherwise."""
    out = []
    kernel = np.ones((5, 5), np.uint8)
    for d in dets:
        x0, y0, x1, y1 = d.bbox
        h, w = det_labels.shape
        ya, yb, xa, xb = max(y0 - 2, 0), min(y1 + 2, h), max(x0 - 2, 0), min(x1 + 2, w)
        sel = det_labels[ya:yb, xa:xb] == d.label
        t = truth_labels[ya:yb, xa:xb]
        overlap = np.bincount(t[sel & (t >= 0)], minlength=n_obj)[:n_obj]
        near = np.zeros(n_obj, int)
        ya2, xa2 = max(ya - 2, 0), max(xa - 2, 0)
        ring = truth_labels[ya2 : min(yb + 2, h), xa2 : min(xb + 2, w)]
        for k in np.unique(ring):
            if k >= 0:
                grown = cv2.dilate((ring == k).view(np.uint8), kernel)
                grown = grown[
                    ya - ya2 : ya - ya2 + sel.shape[0], xa - xa2 : xa - xa2 + sel.shape[1]
                ]
                near[k] = int((sel & (grown > 0)).sum())
        owner = int(near.argmax()) if n_obj and near.max() >= 0.3 * sel.sum() else -1
        out.append((d, overlap, owner))
    return out


def _command_ok(command: str, truth, cfg: ObstacleConfig) -> bool:
    """The truth command, with edge objects (``EDGE_BAND_M``) allowed to count or not."""
    sev = {"go": 0, "slow": 1, "stop": 2}
    lo = hi = 0
    for o in truth.objects:
        if o.occluded:
            continue
        if abs(o.corridor_overlap_m) < EDGE_BAND_M and o.diameter_m >= cfg.min_diameter_m:
            hi = max(hi, _SEV.get(cfg.zone_of(o.distance_m), 0))
        else:
            lo = max(lo, _SEV.get(o.expected_zone, 0))
    return max(lo, 0) <= sev[command] <= max(lo, hi)


def _justified(obj, got, owned, covers, objects) -> bool:
    """A more severe zone is no error when the detection giving it also covers another object
    expected in that zone (the two are merged in one component, the nearer one sets the zone)."""
    if _SEV[got] < _SEV[obj.expected_zone]:
        return False
    for (d, _, _), cov in zip(owned, covers, strict=True):
        if obj.index in cov and d.zone == got:
            if any(k != obj.index and objects[k].expected_zone == got for k in cov):
                return True
    return False


def evaluate_monitor(
    n_frames: int = 200, seed: int = 0, config: ObstacleConfig | None = None
) -> ObstacleReport:
    """Run the monitor on ``n_frames`` random aisles drawn from ``numpy.random.default_rng(seed)``.

    Example:
        >>> report = evaluate_monitor(n_frames=2, seed=0)
        >>> sorted(report.zones)
        ['green', 'red', 'yellow']
    """
    cfg = config or ObstacleConfig()
    intr = tof30_intrinsics()
    rng = np.random.default_rng(seed)
    monitor = ObstacleMonitor(cfg, intr)
    rep = ObstacleReport(n_frames, seed)
    rep.zones = {z: {"total": 0, "in_zone": 0, "missed": 0, "wrong": {}} for z in ZONES}
    latencies = []
    for frame in range(n_frames):
        color, depth, truth = render_aisle(rng, intr, cfg.mount, config=cfg)
        monitor.reset()
        dec = monitor.update(color, depth)
        latencies.append(dec.latency_s)
        rep.blind_frames += int(dec.blind)
        if not _command_ok(dec.command, truth, cfg):
            rep.frames_wrong += 1
            key = f"{truth.command}->{dec.command}"
            rep.wrong_commands[key] = rep.wrong_commands.get(key, 0) + 1
        det = monitor.last_detection
        n_obj = len(truth.objects)
        owned = _owners(det.labels, truth.labels, det.obstacles, n_obj)
        for d, _, owner in owned:
            if owner < 0:
                rep.false_detections[d.zone] = rep.false_detections.get(d.zone, 0) + 1
        covers = [
            {k for k in range(n_obj) if ow == k or ov[k] >= max(2, 0.2 * truth.objects[k].pixels)}
            for _, ov, ow in owned
        ]
        for o in truth.objects:
            hits = [d for (d, _, _), cov in zip(owned, covers, strict=True) if o.index in cov]
            own = [d for d, _, ow in owned if ow == o.index]
            small = o.diameter_m < cfg.min_diameter_m
            in_range = o.in_corridor and o.distance_m <= cfg.max_range_m
            if small:
                if in_range:
                    rep.small_total += 1
                    rep.small_stop += int(any(d.zone == "red" for d in own))
                    rep.small_slow += int(any(d.zone == "yellow" for d in own))
                continue
            reaches = o.distance_m <= cfg.max_range_m
            if abs(o.corridor_overlap_m) < EDGE_BAND_M and reaches:
                rep.edge_total += 1
                rep.edge_triggered += int(any(d.zone in ("red", "yellow") for d in hits))
                continue
            if o.expected_zone == "none":
                rep.outside_total += 1
                rep.outside_triggered += int(any(d.zone in ("red", "yellow") for d in own))
                continue
            if o.occluded:
                rep.occluded += 1
                continue
            row = rep.zones[o.expected_zone]
            row["total"] += 1
            if not hits:
                row["missed"] += 1
                got = "missed"
            else:
                got = max((d.zone for d in hits), key=_SEV.__getitem__)
                if got != o.expected_zone and _justified(o, got, owned, covers, truth.objects):
                    rep.merged += 1
                    got = o.expected_zone
                if got == o.expected_zone:
                    row["in_zone"] += 1
                else:
                    row["wrong"][got] = row["wrong"].get(got, 0) + 1
            if got != o.expected_zone:
                rep.failures.append({"frame": frame, "kind": o.kind, "diameter_m": o.diameter_m,
                                     "distance_m": o.distance_m, "lateral_m": o.lateral_m,
                                     "pixels": o.pixels, "expected": o.expected_zone,
                                     "got": got})  # fmt: skip
    lat = np.asarray(latencies) * 1e3
    rep.latency_ms = {"median": float(np.median(lat)), "p95": float(np.percentile(lat, 95))}
    return rep
