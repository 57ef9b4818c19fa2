"""``pickpoint experiment ctd-compare``: seed 002 Table 3 - detectors on RGB and RGB-D.

Rows (seed 002 §3.3, Table 3), each trained from scratch with identical frames, labels, epochs
and image size, then scored by the same code (:func:`pickpoint.eval.seed002.detection_metrics`
on the test split):

* **YOLOv5-s**: Ultralytics' ``yolov5.yaml`` at scale s - Ultralytics' *anchor-free* YOLOv5
  (the "u" head of its v8 generation), not the anchor-based original of the paper's [40];
* **Faster R-CNN** and **SSDLite**: torchvision, ``weights=None``, MobileNetV3 backbones, the
  first convolution widened to 4 channels for RGB-D (:mod:`pickpoint.eval.torchvision_peers`);
* **YOLOv7-tiny**: pickpoint's ``yolov7-tiny-ctd`` network with standard NMS and no Classness,
  on ``rgb`` and on ``bgrd`` (colour + encoded depth) input;
* **YOLOv7-tiny-CTD**: the same network on the ``ctd`` encoding, scored with Classness (Eq. 10)
  and CWD-NMS (Eq. 11) - seed 002's method, with the method's default candidate gate (network
  score >= 0.1; without a gate Classness ranks every candidate by depth alone and AP collapses,
  ``pickpoint experiment nms``).

RGB rows read the ``rgb`` dataset, RGB-D rows the ``bgrd`` one and the CTD row the ``ctd`` one:
the same frames written by ``pickpoint synth --task fruit`` with three ``--encoding`` values
(checked: their label files must be identical). Runs are resumable: a row with ``metrics.json``
is reused, a row with weights is evaluated without training.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.errors import ConfigError
from pickpoint.eval.dataset import load_split, resolve_data_yaml
from pickpoint.eval.instances import Instances
from pickpoint.eval.seed002 import detection_metrics, split_depths

__all__ = ["COMPARE_ROWS", "CompareRow", "compare_rows", "run_ctd_compare"]


@dataclass(frozen=True)
class CompareRow:
    """A row of Table 3: display name, input (``RGB``/``RGB-D``), kind (``yolo``/``peer``),
    the network (an Ultralytics or pickpoint YAML, or a torchvision peer name), the dataset
    encoding and the post-processing (``ultralytics`` NMS or ``ctd``)."""

    name: str
    input: str
    kind: str
    network: str
    encoding: str
    post: str = "ultralytics"

    @property
    def slug(self) -> str:
        return "".join(c if c.isalnum() else "_" for c in f"{self.name}-{self.input}").lower()


COMPARE_ROWS: tuple[CompareRow, ...] = (
    CompareRow("YOLOv5-s", "RGB", "yolo", "yolov5s.yaml", "rgb"),
    CompareRow("YOLOv5-s", "RGB-D", "yolo", "yolov5s.yaml", "bgrd"),
    CompareRow("Faster R-CNN", "RGB", "peer", "fasterrcnn", "rgb"),
    CompareRow("Faster R-CNN", "RGB-D", "peer", "fasterrcnn", "bgrd"),
    CompareRow("SSDLite", "RGB", "peer", "ssdlite", "rgb"),
    CompareRow("SSDLite", "RGB-D", "peer", "ssdlite", "bgrd"),
    CompareRow("YOLOv7-tiny", "RGB", "yolo", "yolov7-tiny-ctd", "rgb"),
    CompareRow("YOLOv7-tiny", "RGB-D", "yolo", "yolov7-tiny-ctd", "bgrd"),
    CompareRow("YOLOv7-tiny-CTD", "RGB-D", "yolo", "yolov7-tiny-ctd", "ctd", "ctd"),
)


def _yolo_cfg(row: CompareRow, out: Path) -> Path:
    """The row's model YAML with one class, its channel count and its encoding declared."""
    import yaml

    from pickpoint.models.factory import load_cfg
    from pickpoint.rgbd.encodings import get_encoding

    enc = get_encoding(row.encoding)
    if row.network.startswith("yolov5"):
        from ultralytics.nn.tasks import yaml_model_load

        cfg = yaml_model_load(row.network)
        cfg.pop("yaml_file", None)
    else:
        cfg, _ = load_cfg(row.network, channels=enc.channels)
    cfg.update(nc=1, channels=enc.channels, input_encoding=enc.name)
    cfg.pop("input_order", None)
    if row.post != "ctd":
        cfg.pop("method", None)
    # Ultralytics reads a YAML's scale from its file name (yolov5s...): keep the network's name
    path = out / "cfg" / f"{Path(row.network).stem}-{row.encoding}.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def _same_labels(yamls: dict[str, Path]) -> None:
    """Refuse datasets whose label files differ: the rows must see the same frames."""
    ref_name, ref = next(iter(yamls.items()))
    ref_root = resolve_data_yaml(ref)[1]
    ref_labels = {
        p.relative_to(ref_root): p.read_bytes() for p in (ref_root / "labels").rglob("*.txt")
    }
    for name, y in yamls.items():
        root = resolve_data_yaml(y)[1]
        labels = {p.relative_to(root): p.read_bytes() for p in (root / "labels").rglob("*.txt")}
        if labels != ref_labels:
            raise ConfigError(
                f"ctd-compare: the {name} dataset {y} does not have the same label files as the "
                f"{ref_name} dataset {ref}; write all three with the same pickpoint synth "
                "--task fruit --n --seed --size and only --encoding changed"
            )


def _predictor(row: CompareRow, weights: Path, imgsz: int, split, depths):
    """A function image index -> (Instances, seconds) for the row's trained model."""
    if row.kind == "peer":
        from pickpoint.eval.torchvision_peers import build_peer, load_peer_weights, predict_peer

        channels = 4 if row.input == "RGB-D" else 3
        model = load_peer_weights(build_peer(row.network, channels, 1, imgsz, **_peer_kw(row)),
                                  weights).eval()  # fmt: skip

        def run(i: int):
            x = split.read(i)
            t0 = time.perf_counter()
            b, s, c = predict_peer(model, [x], conf=0.001)[0]
            return Instances(b, c, s), time.perf_counter() - t0

        return run, model
    from pickpoint.models import PickpointYOLO

    model = PickpointYOLO(str(weights))
    if row.post == "ctd":
        import cv2

        from pickpoint.models.candidates import raw_candidates
        from pickpoint.pipeline.methods.ctd import CTDOptions, score_and_suppress
        from pickpoint.rgbd.encode import FAR_MM, NEAR_MM
        from pickpoint.rgbd.images import read_image

        opts = CTDOptions()  # the method's defaults: candidates gated at network score 0.1

        def run(i: int):
            x = split.read(i)
            d = read_image(depths[i], cv2.IMREAD_UNCHANGED, "depth image")
            t0 = time.perf_counter()
            c = raw_candidates(model, [x], imgsz, conf=opts.candidate_conf)[0]
            p = score_and_suppress(c, d, opts, NEAR_MM, FAR_MM, conf=0.001)
            dt = time.perf_counter() - t0
            return Instances(p.boxes.astype(np.float64), p.classes, p.scores.astype(float)), dt

        return run, model

    def run(i: int):
        x = split.read(i)
        t0 = time.perf_counter()
        r = model.predict(x, imgsz=imgsz, conf=0.001, iou=0.7, verbose=False)[0]
        return Instances.from_ultralytics(r), time.perf_counter() - t0

    return run, model


def compare_rows(
    rows: Sequence[CompareRow],
    yamls: dict[str, Path],
    out: Path,
    epochs: int,
    imgsz: int,
    batch: int,
    seed: int = 0,
    workers: int = 0,
    log: Callable[[str], None] = print,
) -> list[dict[str, Any]]:
    """Train (or reuse) and evaluate each row; one record per row."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    _same_labels(yamls)
    records = []
    for k, row in enumerate(rows, 1):
        run_dir = out / "runs" / f"{row.slug}-s{seed}"
        done = run_dir / "metrics.json"
        if done.is_file():
            log(f"[{k}/{len(rows)}] {row.name} {row.input}: done earlier, reusing {done}")
            records.append(json.loads(done.read_text()))
            continue
        data = yamls[row.encoding]
        log(f"[{k}/{len(rows)}] {row.name} {row.input}: {row.network} on {row.encoding}")
        if row.kind == "peer":
            from pickpoint.eval.torchvision_peers import build_peer, train_peer

            weights = run_dir / "last.pt"
            channels = 4 if row.input == "RGB-D" else 3
            model = build_peer(row.network, channels, 1, imgsz, seed=seed, **_peer_kw(row))
            train_peer(model, data, epochs, batch, 0.01, seed, imgsz, run_dir, workers)
        else:
            from pickpoint.models import PickpointYOLO

            weights = run_dir / "weights" / "last.pt"
            if not weights.is_file():
                PickpointYOLO(str(_yolo_cfg(row, out))).train(
                    data=str(data), epochs=epochs, imgsz=imgsz, batch=batch, nbs=batch,
                    workers=workers, seed=seed, deterministic=True, project=str(run_dir.parent),
                    name=run_dir.name, exist_ok=True, plots=False, val=False, verbose=False,
                )  # fmt: skip
        split = load_split(data, "test")
        depths = split_depths(split, data) if row.post == "ctd" else None
        run, model = _predictor(row, weights, imgsz, split, depths)
        run(0)  # warm-up
        preds, secs = zip(*(run(i) for i in range(len(split.images))), strict=True)
        rec = {**asdict(row), "seed": seed, "epochs": epochs, "imgsz": imgsz,
               **detection_metrics(list(preds), split.ground_truth),
               "cpu_ms_per_frame": round(statistics.median(secs) * 1e3, 1),
               **_complexity(row, model, imgsz)}  # fmt: skip
        log(f"    mAP50 {rec['map50']:.3f} recall {rec['recall']:.3f} accuracy "
            f"{rec['accuracy']:.3f} {rec['cpu_ms_per_frame']:.0f} ms")  # fmt: skip
        done.parent.mkdir(parents=True, exist_ok=True)
        done.write_text(json.dumps(rec, indent=2))
        records.append(rec)
    return records


def _peer_kw(row: CompareRow) -> dict[str, int]:
    """Faster R-CNN at inference keeps 150 RPN proposals, torchvision's own setting for its
    320 px MobileNetV3 model (``fasterrcnn_mobilenet_v3_large_320_fpn``); the default 1000
    would make its RoI head 5x the cost of the whole network at this size."""
    if row.network == "fasterrcnn":
        return {"rpn_pre_nms_top_n_test": 150, "rpn_post_nms_top_n_test": 150}
    return {}


def _complexity(row: CompareRow, model: Any, imgsz: int) -> dict[str, float]:
    if row.kind == "peer":
        from pickpoint.eval.torchvision_peers import peer_complexity

        c = peer_complexity(model, 4 if row.input == "RGB-D" else 3, imgsz)
        return {"params_m": round(c["params"] / 1e6, 3), "gflops": round(c["gflops"], 2)}
    from pickpoint.eval.efficiency import complexity

    c = complexity(model, imgsz)
    return {"params_m": round(c.params_m, 3), "gflops": round(c.gflops, 2)}


def compare_table(records: Sequence[dict[str, Any]]) -> str:
    """Markdown table in the layout of seed 002 Table 3 plus complexity and CPU time."""
    head = ("| model | input | mAP50 | recall | accuracy | precision | params (M) | GFLOPs | "
            "CPU ms / frame |\n|---|---|---|---|---|---|---|---|---|\n")  # fmt: skip
    return (
        head
        + "\n".join(
            f"| {r['name']} | {r['input']} | {r['map50']:.3f} | {r['recall']:.3f} | "
            f"{r['accuracy']:.3f} | {r['precision']:.3f} | {r['params_m']:.2f} | {r['gflops']:.1f} "
            f"| {r['cpu_ms_per_frame']:.0f} |"
            for r in records
        )
        + "\n"
    )


def run_ctd_compare(args: Any) -> int:
    """The ``experiment ctd-compare`` command (see :mod:`pickpoint.eval.commands`)."""
    from pickpoint.eval.report import write_records_table

    if not (args.data_rgb and args.data_rgbd):
        raise ConfigError("experiment ctd-compare: give --data (ctd), --data-rgb and --data-rgbd")
    yamls = {"ctd": Path(args.data), "rgb": Path(args.data_rgb), "bgrd": Path(args.data_rgbd)}
    rows = COMPARE_ROWS
    if args.rows:
        wanted = set(args.rows)
        rows = tuple(r for r in COMPARE_ROWS if r.slug in wanted or r.name in wanted)
        if not rows:
            raise ConfigError(f"unknown rows {sorted(wanted)}; rows are "
                              f"{[r.slug for r in COMPARE_ROWS]}")  # fmt: skip
    out = Path(args.out or "runs/experiment/ctd-compare").resolve()
    records = compare_rows(rows, yamls, out, args.epochs, args.imgsz, args.batch,
                           args.seeds[0], args.workers)  # fmt: skip
    table = compare_table(records)
    title = "Detectors on RGB and RGB-D (seed 002 Table 3 layout)"
    path = write_records_table(out, title, table, records)
    print(table)
    print(f"report: {path}")
    return 0
