"""Ultralytics' multi-GPU (DDP) launch file works for a pickpoint trainer (docs/scale.md, DDP).

With ``device=0,1`` Ultralytics 8.4 does not train in the calling process: ``BaseTrainer.train``
calls ``ultralytics.utils.dist.generate_ddp_command``, whose ``generate_ddp_file`` writes a
``.pt`` (the trainer *class*, its args, the built model and the callbacks, pickled with
cloudpickle) and a ``.py`` that, under ``torch.distributed.run``, unpickles them in fresh
interpreters and calls ``trainer.train()``. Our classes are pickled by reference, so the fresh
interpreter must be able to import them, and importing them must register pickpoint's plug-ins.

Covered here, on the CPU: the file Ultralytics itself generates for a
:class:`~pickpoint.models.trainer.PickpointPoseTrainer` holding a StarBL-YOLO (C2f-Star,
coordinate attention, L1 keypoint loss) is run with ``python FILE`` in a fresh subprocess, with
the environment variables ``torch.distributed.run`` gives a rank-0 worker of a 1-process world
(``RANK=0 LOCAL_RANK=0 WORLD_SIZE=1 MASTER_ADDR MASTER_PORT``). It unpickles the trainer and model
there, trains one epoch and writes ``last.pt``, which loads here (restricted unpickling) with the
same parameter count and layer types as the in-process model.

Not covered (no GPU here, ever, in CI): the process group itself. Ultralytics counts CPU devices as
world size 0 (``BaseTrainer.__init__``), so it never calls ``_setup_ddp`` / ``init_process_group``
on the CPU, gloo or not, and there is no CPU DDP to run; neither are the ``torch.distributed.run``
launch of two workers, NCCL, gradient all-reduce, the per-GPU batch split nor the rank-0-only
saving. Those need ``pickpoint train --device 0,1`` on a 2-GPU machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import pickpoint.models as pm
from pickpoint.models.modules import C2fStar, CoordAtt

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def ddp_files(pose_data, tiny_train, tmp_path):
    """(generated .py, in-process trainer) for a 1-epoch StarBL-YOLO run; files removed after."""
    from ultralytics.utils.dist import generate_ddp_file

    from pickpoint.models.trainer import PickpointPoseTrainer

    yolo = pm.create("starbl-yolo")
    overrides = {
        **tiny_train,
        "val": False,
        "model": yolo.cfg,
        "data": str(pose_data),
        "project": str(tmp_path / "runs"),
        "name": "ddp",
        "task": "pose",
    }
    trainer = PickpointPoseTrainer(overrides=overrides)
    trainer.model_cfg = yolo.model.yaml
    # What Model.train does before trainer.train() (and so before the DDP file is generated).
    trainer.model = trainer.get_model(cfg=yolo.model.yaml, weights=None, verbose=False)
    file = Path(generate_ddp_file(trainer))
    yield file, trainer
    for f in (file, file.with_suffix(".pt")):
        f.unlink(missing_ok=True)


def test_generated_ddp_file_trains_a_pickpoint_model_in_a_fresh_interpreter(ddp_files):
    file, trainer = ddp_files
    text = file.read_text()
    assert 'state["trainer"](cfg=cfg' in text and "trainer.train()" in text  # Ultralytics' shape
    env = {
        **os.environ,
        "RANK": "0",
        "LOCAL_RANK": "0",
        "WORLD_SIZE": "1",
        "LOCAL_WORLD_SIZE": "1",
        "MASTER_ADDR": "127.0.0.1",
        "MASTER_PORT": "29517",
    }
    run = subprocess.run(
        [sys.executable, str(file)], env=env, cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    last = Path(trainer.save_dir) / "weights" / "last.pt"
    assert last.is_file(), f"no {last}; stderr: {run.stderr[-2000:]}"

    trained = pm.create(str(last)).model  # restricted unpickling, as everywhere
    built = trainer.model
    n_built = sum(p.numel() for p in built.parameters())
    assert sum(p.numel() for p in trained.parameters()) == n_built
    assert n_built == 2_726_007  # docs/models.md: 2.726 M as built (4 channels, 2 classes)
    kinds = [type(m) for m in trained.model]
    assert kinds == [type(m) for m in built.model]
    assert C2fStar in kinds and CoordAtt in kinds
    assert type(trained).__name__ == "PickpointPoseModel"
    assert trained.yaml["kpt_loss"] == "l1"  # the seed 000 §2.2.4 loss choice travelled too
