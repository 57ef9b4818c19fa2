"""``pickpoint explain``: Grad-CAM heat maps of a model's detections (seed 001 §2.7, Fig. 10).

For every frame of ``--source`` (an image, a colour image with ``--depth``, a folder: the file
rules of ``pickpoint detect``) and every chosen detection, writes
``<out>/<frame>_det<k>_<class>.png`` (the map over the image, the box and, for pose models, the
keypoints) and one ``<out>/explain.json`` listing each detection's class, confidence, box,
anchor, hooked layers, the map's peak and the share of its mass inside the box
(:meth:`pickpoint.eval.gradcam.Explanation.to_dict`). ``k`` is the detection's rank in the
frame (``--index``). docs/explain.md says how to read the maps.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from pickpoint.models.checkpoints import add_trust_argument, with_trust

__all__ = ["parse_layers", "register", "run_explain"]


def parse_layers(text: str | None) -> tuple[int, ...] | None:
    """``"16,19,22"`` -> ``(16, 19, 22)``; None/"" -> None (the head's inputs)."""
    from pickpoint.errors import ConfigError

    if not text:
        return None
    try:
        return tuple(int(p) for p in str(text).split(",") if p.strip())
    except ValueError:
        raise ConfigError(
            f"--layer must be a layer index or a comma-separated list of them, got {text!r}"
        ) from None


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-") or "class"


def _draw(image_rgb: Any, e: Any) -> Any:
    """The detection's box, label and keypoints on ``image_rgb`` (copied)."""
    import cv2
    import numpy as np

    img = np.ascontiguousarray(image_rgb).copy()
    d = e.detection
    x0, y0, x1, y1 = (int(round(float(v))) for v in d.xyxy)
    cv2.rectangle(img, (x0, y0), (x1, y1), (255, 255, 255), 2)
    conf = f" {d.conf:.2f}" if np.isfinite(d.conf) else ""
    cv2.putText(
        img,
        f"{e.name}{conf}",
        (x0, max(y0 - 4, 10)),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    if d.keypoints is not None:
        for j, p in enumerate(d.keypoints):
            hot = e.target == f"keypoint:{j}"
            centre = (int(round(float(p[0]))), int(round(float(p[1]))))
            cv2.circle(img, centre, 4 if hot else 2, (255, 0, 255) if hot else (255, 255, 0), -1)
    return img


def run_explain(
    model: Any,
    source: str | Path,
    out: str | Path,
    *,
    depth: str | Path | None = None,
    rig: str | Path | None = None,
    class_name: str | None = None,
    index: int | None = None,
    layer: int | tuple[int, ...] | None = None,
    keypoint: int | None = None,
    conf: float = 0.25,
    iou: float = 0.7,
    imgsz: int | None = None,
    alpha: float = 0.5,
    trust_checkpoint: bool = False,
    stream: Any = None,
) -> list[dict[str, Any]]:
    """Explain the chosen detections of every frame of ``source``; returns the JSON records.

    ``model``: a checkpoint path, a packaged name (untrained weights), ``"default"`` (the
    shipped StarBL-YOLO) or a loaded model. ``class_name`` keeps that class, ``index`` keeps
    detection ``index`` of each frame (both: both must hold). A frame with nothing to explain
    is named on ``stream`` (stderr) and skipped.

    Raises:
        PickpointError: a missing source or model, an unknown class, a layer out of range, a
            bad threshold, or no detection to explain in any frame
            (:class:`~pickpoint.eval.gradcam.NoDetectionsError`).
    """
    import cv2

    from pickpoint.errors import ConfigError, FileFormatError, PickpointError
    from pickpoint.eval.gradcam import GradCAM, NoDetectionsError, overlay_heatmap, resolve_layers
    from pickpoint.rgbd.sources import open_source

    stream = stream or sys.stderr
    for v, what in ((conf, "--conf"), (iou, "--iou"), (alpha, "--alpha")):
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"{what} must be in [0, 1], got {v}")
    if index is not None and index < 0:
        raise ConfigError(f"--index must be >= 0, got {index}")
    src = open_source(source, depth, rig=rig)
    if isinstance(model, str | Path):
        from pickpoint.models import PickpointYOLO

        text = str(model)
        if text == "default":
            from pickpoint.pipeline.weights import default_weights

            text = str(default_weights())
        model = PickpointYOLO(text, trust_checkpoint=trust_checkpoint)
    layers = resolve_layers(model, layer)  # fails before any frame is read
    head = model.model.model[-1]
    if keypoint is not None and not getattr(head, "kpt_shape", None):
        raise ConfigError(
            f"--keypoint needs a pose model; this one has a {type(head).__name__} head"
        )
    names = {int(k): str(v) for k, v in dict(model.names).items()}
    if class_name is not None and class_name not in names.values():
        raise ConfigError(
            f"unknown class {class_name!r}: this model's classes are "
            f"{', '.join(repr(n) for n in names.values())}"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileFormatError(f"--out {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    skipped: list[str] = []
    for item in src:
        frame = item.load()
        try:
            cam = GradCAM(model, frame, layers, imgsz=imgsz)
        except PickpointError as exc:  # name the frame: e.g. an RGB image for an RGB-D model
            raise type(exc)(f"{item.origin}: {exc}") from None
        found = cam.detections(conf, iou)
        chosen = [
            d
            for d in found
            if (class_name is None or names.get(d.class_id) == class_name)
            and (index is None or d.index == index)
        ]
        if not chosen:
            why = f"{len(found)} detection(s) above conf {conf}"
            wanted = [f"class {class_name!r}"] if class_name is not None else []
            wanted += [f"index {index}"] if index is not None else []
            if found and wanted:
                why += f", none with {' and '.join(wanted)}"
            print(f"pickpoint explain: skipped {item.origin}: {why}", file=stream)
            skipped.append(why)
            continue
        for det in chosen:
            e = cam.explain(det, keypoint)
            name = f"{item.frame_id}_det{det.index}_{_slug(e.name)}.png"
            vis = _draw(overlay_heatmap(cam.image_rgb, e.cam, alpha), e)
            if not cv2.imwrite(str(out / name), vis[..., ::-1]):
                raise FileFormatError(f"{out / name}: OpenCV could not write the overlay")
            records.append(
                {"frame": item.frame_id, "source": str(item.origin), "image": name, **e.to_dict()}
            )
    if not records:
        last = f" ({skipped[-1]})" if skipped else ""
        raise NoDetectionsError(
            f"nothing to explain in {len(skipped)} frame(s) of {source}"
            f"{last}; lower --conf (an untrained model scores below 0.01)"
        )
    doc = {
        "model": str(getattr(model, "model_name", "") or ""),
        "layers": list(layers),
        "target": records[0]["target"],
        "conf": conf,
        "iou": iou,
        "detections": records,
    }
    (out / "explain.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return records


def _cmd(args: argparse.Namespace) -> int:
    records = run_explain(
        args.model,
        args.source,
        args.out,
        depth=args.depth,
        rig=args.rig,
        class_name=args.class_name,
        index=args.index,
        layer=parse_layers(args.layer),
        keypoint=args.keypoint,
        conf=args.conf,
        iou=args.iou,
        imgsz=args.imgsz,
        alpha=args.alpha,
        trust_checkpoint=args.trust_checkpoint,
    )
    for r in records:
        share = "-" if r["box_share"] is None else f"{100 * r['box_share']:.0f}%"
        peak = "-" if r["peak"] is None else f"({r['peak']['x']}, {r['peak']['y']})"
        print(
            f"{r['image']}: {r['class']} conf {r['conf']:.3g}, peak {peak}, {share} of the "
            "map inside the box"
        )
    print(f"{len(records)} map(s); {Path(args.out) / 'explain.json'}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "explain",
        help="Grad-CAM heat maps of a model's detections (seed 001 Fig. 10)",
        description=(
            "Grad-CAM (seed 001 §2.7): where in the image the evidence for each detection's "
            "class score (or, with --keypoint, a keypoint's confidence) lies, at the neck "
            "layers that feed the head unless --layer says otherwise. Writes "
            "<frame>_det<k>_<class>.png overlays and explain.json (docs/explain.md)."
        ),
    )
    p.add_argument(
        "--model",
        default="default",
        help="a .pt checkpoint, a packaged name (untrained) or 'default' (the shipped StarBL-YOLO)",
    )
    p.add_argument(
        "--source",
        required=True,
        help="image, colour image with --depth, or folder (the file rules of `pickpoint detect`)",
    )
    p.add_argument("--depth", help="depth file for a single colour image")
    p.add_argument("--rig", help="camera rig YAML (the ctd encoding needs intrinsics)")
    p.add_argument("--class", dest="class_name", metavar="NAME", help="only this class")
    p.add_argument(
        "--index", type=int, metavar="I", help="only detection I of each frame (0 = best)"
    )
    p.add_argument(
        "--layer",
        metavar="L[,L...]",
        help="layer index(es) to explain at "
        "(default: the head's inputs, the neck's P3/P4/P5 outputs)",
    )
    p.add_argument(
        "--keypoint",
        type=int,
        metavar="K",
        help="pose models: explain keypoint K's confidence instead of the class score",
    )
    p.add_argument("--conf", type=float, default=0.25, help="confidence threshold (0.25)")
    p.add_argument("--iou", type=float, default=0.7, help="NMS IoU threshold (0.7)")
    p.add_argument("--imgsz", type=int, help="network input size (default: the training size)")
    p.add_argument("--alpha", type=float, default=0.5, help="heat map opacity (0.5)")
    p.add_argument("--out", default="runs/explain", help="output folder (runs/explain)")
    add_trust_argument(p)
    p.set_defaults(func=with_trust(_cmd))
