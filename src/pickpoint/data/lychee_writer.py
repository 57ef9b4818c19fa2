"""Write the lychee dataset of seed 003: detection + branch segmentation + raw ground truth.

Layout (all paths relative; docs/data.md, "Lychee scenes (seed 003)")::

    OUT/
      data.yaml                  Ultralytics detection: images/<split>, names {0: lychee},
                                 channels 3, encoding rgb (no ``path`` key)
      seg.yaml                   the segmentation view: images/<split> + masks/<split>,
                                 names {0: background, 1: branch}, ignore_index 255
      images/<split>/<fid>.png   the frame in the input encoding (default rgb)
      labels/<split>/<fid>.txt   0 cx cy w h, one line per labelled fruit
      masks/<split>/<fid>.png    uint8 branch mask: 0 background, 1 branch (255 reserved)
      raw/                       colour, depth (uint16 mm), instances, rig.yaml and
                                 <fid>.json with "task": "lychee" and the "lychee" object
      contact_sheet.png          --contact-sheet
      synth.yaml                 parameters, seed and stats (light / occlusion counts, frames/s)

Frame ``i`` is drawn from ``default_rng([seed, i])`` (:class:`LycheeGenerator`), so the same
seed writes the same bytes. Called by :func:`pickpoint.data.writer.write_dataset` for
``task="lychee"``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pickpoint.data.contact_sheet import contact_sheet
from pickpoint.data.ground_truth import ground_truth
from pickpoint.data.lychee_task import (
    CLASS_NAMES,
    LycheeGenerator,
    branch_mask,
    draw_lychee_labels,
    lychee_annotation,
    lychee_gt,
    lychee_targets,
)
from pickpoint.data.output import (
    _imwrite,
    _interrupted,
    _mark_incomplete,
    _prepare_out,
    _settle,
    encode_training_image,
)
from pickpoint.data.split import SPLITS, split_sources
from pickpoint.data.synth import SynthFrame, SynthParams
from pickpoint.data.synth.lychee_scene import KIND_ROLES, LIGHT_SHARES, LYCHEE_PARAMS
from pickpoint.errors import ConfigError
from pickpoint.files import INCOMPLETE_MARKER
from pickpoint.progress import progress as progress_bar

__all__ = ["SEG_YAML", "LycheeStats", "write_lychee_dataset"]

#: ``seg.yaml``, verbatim (read by the branch-segmentation trainer).
SEG_YAML = """\
path: .              # relative to this file's folder
train: images/train
val: images/val
test: images/test
masks: masks         # the mask of images/<split>/<name>.png is masks/<split>/<name>.png
names: {0: background, 1: branch}
ignore_index: 255
"""
_OCCLUSIONS = ("none", "fruit", "leaf", "both")


@dataclass
class LycheeStats:
    frames: int = 0
    images: int = 0
    per_split: dict[str, int] = field(default_factory=lambda: dict.fromkeys(SPLITS, 0))
    fruits: int = 0
    fruits_labelled: int = 0
    clusters: int = 0  #: near clusters (background ones are counted apart)
    clusters_labelled: int = 0  #: near clusters with >= 1 labelled fruit
    clusters_background: int = 0
    cut_visible: int = 0
    branch_visible: int = 0
    light: dict[str, int] = field(default_factory=lambda: dict.fromkeys(LIGHT_SHARES, 0))
    occlusion: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_OCCLUSIONS, 0))
    branch_pixel_share: float = 0.0
    seconds: float = 0.0

    @property
    def frames_per_second(self) -> float:
        return self.frames / max(self.seconds, 1e-9)

    def to_dict(self) -> dict[str, Any]:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "seconds"}
        d["branch_pixel_share"] = round(self.branch_pixel_share / max(self.frames, 1), 5)
        return d


def write_lychee_dataset(
    out: str | Path,
    n: int,
    seed: int = 0,
    params: SynthParams | None = None,
    ratios: Sequence[float] = (8, 1, 1),
    sheet: bool = False,
    augment: str = "none",
    progress: bool = True,
    sheet_frames: int = 6,
    overwrite: bool = False,
    encoding: str | None = None,
    coco: bool = False,
    labelme: bool = False,
    occluded_visibility: int = 0,
) -> LycheeStats:
    """Generate ``n`` lychee frames into ``out`` (module docstring layout); ``params=None``
    means :class:`SynthParams` with :data:`LYCHEE_PARAMS`. Only ``augment="none"`` exists for
    this task (the masks and cut points would have to follow every warp), and no COCO /
    LabelMe export or keypoint visibility option (there are no keypoints)."""
    import yaml

    from pickpoint.data.formats.yolo_pose import write_data_yaml, write_labels
    from pickpoint.data.writer import WRITER_THREAD_PREFIX
    from pickpoint.rgbd import CameraRig
    from pickpoint.rgbd.encode import FAR_MM, NEAR_MM
    from pickpoint.rgbd.encodings import get_encoding, write_encoded_image

    if augment != "none":
        raise ConfigError(
            f"synth: --augment {augment} is not supported for --task lychee (its branch masks "
            "and cut points are not warped); use --augment none"
        )
    if coco or labelme or occluded_visibility:
        raise ConfigError(
            "synth: --coco, --labelme and --occluded-visibility do not apply to --task lychee "
            "(a detection dataset without keypoints plus branch masks)"
        )
    if not isinstance(n, int | np.integer) or n < 1:
        raise ConfigError(f"synth: --n must be >= 1, got {n!r}")
    try:
        enc = get_encoding("rgb" if encoding is None else encoding)
    except ConfigError as exc:
        raise ConfigError(f"synth: --encoding: {exc}") from None
    params = params or SynthParams().replace(**LYCHEE_PARAMS)
    out = Path(out)
    _prepare_out(out, overwrite)  # marks OUT incomplete when it removes an earlier run
    for extra in ("masks", "seg.yaml"):  # not among the shared writer's outputs
        p = out / extra
        if p.is_dir():
            import shutil

            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    _mark_incomplete(out)
    gen = LycheeGenerator(params, seed)
    ids = [gen.frame_id(i) for i in range(n)]
    split_of = split_sources(ids, ratios, seed)
    raw = out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    for s in SPLITS:
        for d in ("images", "labels", "masks"):
            (out / d / s).mkdir(parents=True, exist_ok=True)
    rig = CameraRig.from_intrinsics(gen.intrinsics)
    rig.save(raw / "rig.yaml")
    stats = LycheeStats()
    sheet_list: list[SynthFrame] = []
    t0 = time.perf_counter()
    bar = progress_bar(n, "synth", enabled=progress)
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=WRITER_THREAD_PREFIX)
    jobs: list[Future] = []
    try:
        for i, fid in enumerate(ids):
            frame = gen.frame(i)
            split = split_of[fid]
            mask = branch_mask(frame)
            targets = lychee_targets(frame, mask)
            ann = lychee_annotation(frame, targets)
            jobs.append(
                pool.submit(_imwrite, raw / f"{fid}_color.png", frame.color[..., ::-1].copy())
            )
            jobs.append(pool.submit(_imwrite, raw / f"{fid}_depth.png", frame.depth_mm))
            jobs.append(
                pool.submit(
                    _imwrite, raw / f"{fid}_instances.png", frame.instances.astype(np.uint16)
                )
            )
            jobs.append(pool.submit(_imwrite, out / "masks" / split / f"{fid}.png", mask))
            gt = ground_truth(frame, split, seed, i)
            gt["task"] = "lychee"
            gt["lychee_classes"] = list(CLASS_NAMES)
            gt["lychee_kind_roles"] = {str(k): v for k, v in KIND_ROLES.items()}
            gt["lychee"] = lychee_gt(targets)
            (raw / f"{fid}.json").write_text(
                json.dumps(gt, separators=(",", ":")), encoding="utf-8"
            )
            x = encode_training_image(enc, frame.color, frame.depth_mm, rig, fid)
            jobs.append(pool.submit(write_encoded_image, out / "images" / split / f"{fid}.png",
                                    x, enc, NEAR_MM, FAR_MM))  # fmt: skip
            write_labels(out / "labels" / split / f"{fid}.txt", ann)
            stats.images += 1
            stats.per_split[split] += 1
            stats.frames += 1
            stats.fruits += len(targets.fruits)
            stats.fruits_labelled += sum(t.labelled for t in targets.fruits)
            for c in targets.clusters:
                if c.background:
                    stats.clusters_background += 1
                    continue
                stats.clusters += 1
                stats.clusters_labelled += c.labelled_fruits > 0
                stats.cut_visible += c.cut_visible
                stats.branch_visible += c.branch_visible
            stats.light[targets.light] += 1
            stats.occlusion[targets.occlusion] += 1
            stats.branch_pixel_share += float(mask.mean())
            if sheet and len(sheet_list) < sheet_frames:
                sheet_list.append(frame)
            bar.update()
            jobs = _settle(jobs)
        for j in jobs:
            j.result()
    except KeyboardInterrupt:
        raise _interrupted(stats.frames, n, out) from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        bar.close()
    write_data_yaml(out / "data.yaml", CLASS_NAMES, None, None, channels=enc.channels,
                    extra={"encoding": enc.name, "task": "detect"})  # fmt: skip
    (out / "seg.yaml").write_text(SEG_YAML, encoding="utf-8")
    if sheet and sheet_list:
        img = contact_sheet(sheet_list, draw=draw_lychee_labels)
        _imwrite(out / "contact_sheet.png", img[..., ::-1], level=9)
    stats.seconds = time.perf_counter() - t0
    meta = {
        "generator": "pickpoint.data.synth.lychee_scene",
        "seed": seed,
        "n": n,
        "task": "lychee",
        "split": list(ratios),
        "augment": augment,
        "light_shares": dict(LIGHT_SHARES),
        "params": params.to_dict(),
        "stats": stats.to_dict(),
        # the one part that differs between runs of the same seed
        "timing": {"seconds": round(stats.seconds, 3),
                   "frames_per_second": round(stats.frames_per_second, 2)},
    }  # fmt: skip
    (out / "synth.yaml").write_text(yaml.safe_dump(meta, sort_keys=False), encoding="utf-8")
    (out / INCOMPLETE_MARKER).unlink()  # the last step: OUT is complete from here on
    return stats
