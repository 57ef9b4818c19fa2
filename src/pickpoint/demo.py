"""``pickpoint demo``: the harvest pipeline end to end on embedded synthetic scenes.

1. Generates a handful of greenhouse scenes with a fixed seed (``pickpoint.data.synth``, seed
   2026: neither the training seed 0 nor the held-out seed 1 of docs/model-card.md);
2. runs :class:`pickpoint.pipeline.HarvestPerception` with the shipped default model;
3. prints, per frame, the targets found and their errors against the generator's exact ground
   truth (pickable precision / recall, picking-point error in px and mm) and writes overlays,
   JSON and ``results.jsonl`` into ``runs/demo/``;
4. writes what the RGB-D core makes of an analytic toy scene into ``runs/demo/core/``: the
   fused 4-channel image (seed 000 §2.2.1), the normal-angle image (seed 002 §2.2.3), the ROI
   mask with its merged patches (seed 002 §2.2.2) and the seed 002 4-channel input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["run_core_demo", "run_fruit_demo", "run_harvest_demo", "run_lychee_demo",
           "run_tomato_demo", "register"]  # fmt: skip


def run_core_demo(out_dir: str | Path = "runs/demo/core") -> dict[str, Path]:
    """Write the RGB-D core images of the toy scene; returns ``{name: path}``."""
    import cv2
    import numpy as np

    from pickpoint.rgbd import (
        CameraRig,
        Intrinsics,
        RGBDFrame,
        ctd_input,
        fuse_rgbd,
        merge_patches,
        normal_angle_image,
        roi_mask,
        roi_patches,
        write_rgbd_png,
    )
    from pickpoint.rgbd.toyscene import ToyScene, render_toy_scene

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    intr = Intrinsics(600.0, 600.0, 319.5, 239.5, 640, 480)
    color, depth, _ = render_toy_scene(ToyScene(), intr)
    frame = RGBDFrame(color, depth, CameraRig.from_intrinsics(intr), frame_id="toy")

    paths = {
        "color": out / "color.png",
        "depth": out / "depth_mm.png",
        "rgbd": out / "rgbd.png",
        "normal_angle": out / "normal_angle.png",
        "roi_mask": out / "roi_mask.png",
        "roi_patches": out / "roi_patches.png",
        "ctd_input": out / "ctd_input.png",
    }
    frame.save(paths["color"], paths["depth"])
    write_rgbd_png(paths["rgbd"], fuse_rgbd(frame))
    cv2.imwrite(str(paths["normal_angle"]), normal_angle_image(depth, intr))
    mask = roi_mask(color, depth)
    cv2.imwrite(str(paths["roi_mask"]), mask.astype(np.uint8) * 255)
    rects = merge_patches(roi_patches(mask, patch=64), (intr.width, intr.height), gap=0, border=16)
    overlay = cv2.cvtColor(color, cv2.COLOR_RGB2BGR)
    for x0, y0, x1, y1 in rects:
        cv2.rectangle(overlay, (int(x0), int(y0)), (int(x1) - 1, int(y1) - 1), (255, 255, 0), 2)
    cv2.imwrite(str(paths["roi_patches"]), overlay)
    cv2.imwrite(str(paths["ctd_input"]), ctd_input(frame))  # L, a, b, masked normal as 4 bytes
    return paths


def _perceive_scenes(out: Path, perceive, n_frames: int, seed: int, gen=None):
    """Yield ``(synth frame, result)`` for ``n_frames`` generated scenes (``gen``: a
    ``SceneGenerator``, default the bunch scenes of ``seed``), after writing each result's JSON,
    its line of ``results.jsonl`` and its overlay into ``out``."""
    import cv2

    from pickpoint.data.synth import SceneGenerator
    from pickpoint.pipeline import draw_result

    out.mkdir(parents=True, exist_ok=True)
    gen = gen or SceneGenerator(seed=seed)
    with open(out / "results.jsonl", "w") as jsonl:
        for i in range(n_frames):
            synth = gen.frame(i)
            frame = synth.rgbd_frame()
            res = perceive(frame)
            res.to_json(out / f"{res.frame_id}.json")
            jsonl.write(res.to_json(indent=None) + "\n")
            cv2.imwrite(str(out / f"{res.frame_id}.png"), draw_result(frame.color, res)[..., ::-1])
            yield synth, res


def run_harvest_demo(
    out_dir: str | Path = "runs/demo", n_frames: int = 4, seed: int = 2026, model: str = "default"
):
    """Generate scenes, detect, score against ground truth; returns (results, score, lines)."""
    from pickpoint.pipeline import HarvestPerception
    from pickpoint.pipeline.evaluate import score_results, synth_ground_truth

    perceive = HarvestPerception(model)
    results, gts, lines = [], [], []
    for synth, res in _perceive_scenes(Path(out_dir), perceive, n_frames, seed):
        gt = synth_ground_truth(synth)
        results.append(res)
        gts.append(gt)
        s = score_results([res], [gt])
        lines.append(
            f"{res.frame_id}: {len(res)} targets ({int(res.pickable.sum())} pickable, "
            f"{res.dropped_out_of_range} out of range) vs {len(gt)} labelled; pickable "
            f"P {s.pickable_precision:.2f} R {s.pickable_recall:.2f}; point error median "
            f"{s.median_px:.1f} px / {s.median_mm:.1f} mm; "
            f"{sum(res.timings_ms.values()):.0f} ms"
        )
        for rank, k in enumerate(res.harvest_sequence[:3]):
            x, y, z = res.xyz_camera[k] * 1000
            lines.append(f"    #{rank + 1} pick at ({x:.0f}, {y:.0f}, {z:.0f}) mm, conf "
                         f"{res.confidence[k]:.2f}")  # fmt: skip
    score = score_results(results, gts)
    return results, score, lines


def run_fruit_demo(
    out_dir: str | Path = "runs/demo-ctd", n_frames: int = 4, seed: int = 2026,
    model: str = "default",
):  # fmt: skip
    """Seed 002 on fresh scenes: single ripe fruit with diameter, gripper opening and the
    "closest fully exposed first" order, scored against the generator (docs/model-card-ctd.md).
    Returns (results, score, lines)."""
    from pickpoint.eval.fruit_scoring import score_fruit_results
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig

    perceive = HarvestPerception(model, config=PerceptionConfig(method="ctd"))
    results, frames, lines = [], [], []
    for synth, res in _perceive_scenes(Path(out_dir), perceive, n_frames, seed):
        results.append(res)
        frames.append(synth)
        s = score_fruit_results([res], [synth])
        exposed = int(res.attributes["x_fully_exposed"].sum()) if len(res) else 0
        lines.append(
            f"{res.frame_id}: {len(res)} ripe fruit ({exposed} judged fully exposed) vs "
            f"{s.tp + s.fn} fully exposed labelled; P {s.precision:.2f} R {s.recall:.2f}; "
            f"diameter error median {s.median('diameter_err_mm'):.1f} mm, centre "
            f"{s.median('centre_err_mm'):.1f} mm; {sum(res.timings_ms.values()):.0f} ms"
        )
        for rank, k in enumerate(res.harvest_sequence[:3]):
            x, y, z = res.xyz_camera[k] * 1000
            d = res.attributes["diameter_m"][k] * 1000
            g = res.attributes["gripper_opening_m"][k] * 1000
            lines.append(f"    #{rank + 1} fruit at ({x:.0f}, {y:.0f}, {z:.0f}) mm, diameter "
                         f"{d:.1f} mm, open the gripper to {g:.1f} mm")  # fmt: skip
    return results, score_fruit_results(results, frames), lines


def run_tomato_demo(
    out_dir: str | Path = "runs/demo-tmppd", n_frames: int = 4, seed: int = 2026,
    model: str = "default",
):  # fmt: skip
    """Seed 001 on fresh large-tomato scenes: pickable tomatoes with cut point p1 and grasp
    points 4/7/8, immature ones counted for yield, scored against the generator
    (docs/model-card-tmppd.md). Returns (results, score, lines)."""
    from pickpoint.data.synth import SceneGenerator, SynthParams
    from pickpoint.data.synth.tomato_scene import TOMATO_PARAMS, generate_tomato_scene
    from pickpoint.eval.tomato_scoring import score_tomato_results
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.tally import tally_counts

    params = SynthParams().replace(**TOMATO_PARAMS)
    gen = SceneGenerator(params, seed, generate_tomato_scene)
    from pickpoint.pipeline.methods.tmppd import WORKING_DISTANCE_MM

    near, far = WORKING_DISTANCE_MM  # seed 001 §2.1, the range the generator labels
    cfg = PerceptionConfig(method="tmppd", near_mm=near, far_mm=far)
    perceive = HarvestPerception(model, config=cfg)
    results, frames, lines = [], [], []
    for synth, res in _perceive_scenes(Path(out_dir), perceive, n_frames, seed, gen):
        results.append(res)
        frames.append(synth)
        d = score_tomato_results([res], [synth], params).to_dict()
        lines.append(
            f"{res.frame_id}: {res.counts.get('pickable', 0)} pickable tomatoes vs "
            f"{d['pickable_targets']} labelled (P {d['precision']:.2f} R {d['recall']:.2f}), "
            f"{res.counts.get('immature', 0)} immature vs {d['immature_true']}; cut point "
            f"median {d['median_cut_error_px_640']:.1f} px / {d['median_cut_error_mm']:.1f} mm; "
            f"{sum(res.timings_ms.values()):.0f} ms"
        )
        for rank, k in enumerate(res.harvest_sequence[:3]):
            cut = res.point("cut")["xyz_base"][k] * 1000
            g = res.point("grasp_1")["xyz_base"][k] * 1000
            lines.append(f"    #{rank + 1} cut at ({cut[0]:.0f}, {cut[1]:.0f}, {cut[2]:.0f}) mm, "
                         f"grasp 4 at ({g[0]:.0f}, {g[1]:.0f}, {g[2]:.0f}) mm")  # fmt: skip
    lines.append(f"yield over the session: {tally_counts(results).counts}")
    return results, score_tomato_results(results, frames, params), lines


def run_lychee_demo(
    out_dir: str | Path = "runs/demo-scm", n_frames: int = 4, seed: int = 2026,
    model: str = "default",
):  # fmt: skip
    """Seed 003 on fresh lychee scenes: fruits, their clusters, the branch mask and each
    cluster's cut on its branch in 3D, scored against the generator (docs/model-card-scm.md).
    Returns (results, score dict, lines)."""
    from pickpoint.data.lychee_task import LycheeGenerator, branch_mask, lychee_gt, lychee_targets
    from pickpoint.data.synth import SynthParams
    from pickpoint.data.synth.lychee_scene import LYCHEE_PARAMS
    from pickpoint.eval.seed003_framework import (
        LycheeImage,
        RecordingSegmenter,
        SCMScore,
        score_frame,
    )
    from pickpoint.pipeline import HarvestPerception, PerceptionConfig
    from pickpoint.pipeline.methods.scm import WORKING_DISTANCE_MM

    gen = LycheeGenerator(SynthParams().replace(**LYCHEE_PARAMS), seed)
    near, far = WORKING_DISTANCE_MM
    perceive = HarvestPerception(model, config=PerceptionConfig(method="scm", near_mm=near,
                                                                 far_mm=far))  # fmt: skip
    seg = RecordingSegmenter.install(perceive)  # scores the mask the method used
    total, results, lines = SCMScore(), [], []
    for synth, res in _perceive_scenes(Path(out_dir), perceive, n_frames, seed, gen):
        truth = lychee_gt(lychee_targets(synth))
        img = LycheeImage(synth.frame_id, synth.color, synth.depth_mm, None, truth,
                          branch_mask(synth))  # fmt: skip
        pred_mask = None if seg is None else seg.last
        one = SCMScore()
        for s in (one, total):
            score_frame(s, res, img, pred_mask)
        d = one.to_dict()
        full = d["rows"]["+ segmentation"]
        n_true = sum(1 for c in truth["clusters"] if c["labelled_fruits"] > 0)
        lines.append(
            f"{res.frame_id}: {res.counts.get('fruits', 0)} fruits vs {d['fruits_true']} "
            f"labelled (P {d['precision']:.2f} R {d['recall']:.2f}), "
            f"{res.counts.get('clusters', 0)} clusters vs {n_true}; cut within 10 px "
            f"{_share(full['cut_within_tol'])} of {d['clusters_scored']} with a visible branch; "
            f"{sum(res.timings_ms.values()):.0f} ms"
        )
        for rank, k in enumerate(res.harvest_sequence[:3]):
            cut = res.point("cut")["xyz_base"][k] * 1000
            lines.append(f"    #{rank + 1} cluster of {int(res.attributes['x_fruits'][k])} fruits,"
                         f" cut at ({cut[0]:.0f}, {cut[1]:.0f}, {cut[2]:.0f}) mm")  # fmt: skip
        results.append(res)
    return results, total.to_dict(), lines


def _share(v) -> str:
    return "-" if v is None else f"{v:.0%}"


def _cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if args.method == "tmppd":
        out = Path(args.out if args.out != "runs/demo" else "runs/demo-tmppd")
        results, score, lines = run_tomato_demo(out, args.frames, args.seed, args.model)
        print(f"pickpoint demo --method tmppd: {len(results)} synthetic frames (seed "
              f"{args.seed}), model {args.model} (seed 001, YOLO-TMPPD)")  # fmt: skip
        for line in lines:
            print("  " + line)
        d = score.to_dict()
        print(f"  overall: pickable precision {d['precision']:.2f}, recall {d['recall']:.2f}; "
              f"cut point median {d['median_cut_error_px_640']:.1f} px, "
              f"{d['median_cut_error_mm']:.1f} mm; grasp points inside the fruit "
              f"{d['grasp_inside_mask']:.0%}")  # fmt: skip
        print(f"  overlays, JSON and results.jsonl in {out.resolve()}")
        return 0
    if args.method == "scm":
        out = Path(args.out if args.out != "runs/demo" else "runs/demo-scm")
        results, d, lines = run_lychee_demo(out, args.frames, args.seed, args.model)
        print(f"pickpoint demo --method scm: {len(results)} synthetic frames (seed {args.seed}), "
              f"model {args.model} (seed 003, YOLO-SCM + DeepLab v3+ branches)")  # fmt: skip
        for line in lines:
            print("  " + line)
        full, seg = d["rows"]["+ segmentation"], d["segmentation"]
        print(f"  overall: fruit precision {d['precision']:.2f}, recall {d['recall']:.2f}; "
              f"cluster ARI {full['ari_mean'] or float('nan'):.2f}; cut within 10 px "
              f"{_share(full['cut_within_tol'])} of {d['clusters_scored']} clusters; branch "
              f"mIoU {seg['miou'] if seg else float('nan'):.2f}")  # fmt: skip
        print(f"  overlays, JSON and results.jsonl in {out.resolve()}")
        return 0
    if args.method == "ctd":
        out = Path(args.out if args.out != "runs/demo" else "runs/demo-ctd")
        results, score, lines = run_fruit_demo(out, args.frames, args.seed, args.model)
        print(f"pickpoint demo --method ctd: {len(results)} synthetic frames (seed {args.seed}), "
              f"model {args.model} (seed 002, YOLOv7-tiny-CTD)")  # fmt: skip
        for line in lines:
            print("  " + line)
        d = score.to_dict()
        print(f"  overall (fully exposed ripe fruit): precision {d['precision']:.2f}, recall "
              f"{d['recall']:.2f}; diameter error median {d['median_diameter_error_mm']:.1f} "
              f"mm, centre {d['median_centre_error_mm']:.1f} mm over {score.tp} matched "
              "fruit")  # fmt: skip
        print(f"  overlays, JSON and results.jsonl in {out.resolve()}")
        return 0
    results, score, lines = run_harvest_demo(out, args.frames, args.seed, args.model)
    print(f"pickpoint demo: {len(results)} synthetic frames (seed {args.seed}), model {args.model}")
    for line in lines:
        print("  " + line)
    print(
        f"  overall: pickable precision {score.pickable_precision:.2f}, recall "
        f"{score.pickable_recall:.2f}; picking point median {score.median_px:.1f} px, "
        f"{score.median_mm:.1f} mm over {score.error_mm.size} matched points"
    )
    paths = run_core_demo(out / "core")
    print(f"  overlays, JSON and results.jsonl in {out.resolve()}")
    print(f"  RGB-D core images ({len(paths)}) in {(out / 'core').resolve()}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("demo", help="harvest perception on embedded synthetic scenes")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--frames", type=int, default=4, help="number of scenes (default 4)")
    p.add_argument("--seed", type=int, default=2026, help="scene seed (default 2026)")
    p.add_argument("--model", default="default", help="'default' (the method's shipped model) "
                   "or a .pt checkpoint")  # fmt: skip
    p.add_argument("--method", choices=("starbl", "tmppd", "ctd", "scm"), default="starbl",
                   help="starbl: bunches and their cutting point (seed 000, default); tmppd: "
                   "large tomatoes, ripeness, cut and grasp points, yield (seed 001); ctd: single "
                   "ripe fruit with diameter and gripper opening (seed 002); scm: lychee "
                   "clusters and the cut on their branch (seed 003)")  # fmt: skip
    p.set_defaults(func=_cmd_demo)
