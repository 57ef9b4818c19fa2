"""What the model-card scripts read from an Ultralytics training run folder."""

from __future__ import annotations

import csv
from pathlib import Path


def last_epoch(run: Path) -> dict[str, str]:
    """The last row of ``run/results.csv`` (stripped keys and values); ``{}`` without one."""
    path = Path(run) / "results.csv"
    if not path.is_file():
        return {}
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return {k.strip(): v.strip() for k, v in rows[-1].items()} if rows else {}


def training_record(run: Path, weights: Path) -> tuple[str, dict[str, object]]:
    """(training arguments as YAML text, last epoch's metrics) of the run that made
    ``weights``: from the run folder (``args.yaml``, ``results.csv``) when it is on this
    machine, else from the checkpoint, which keeps both (``train_args``, ``train_results``:
    one list per column). ``("(n/a)", {})`` when neither has them."""
    run = Path(run)
    if (run / "args.yaml").is_file():
        return (run / "args.yaml").read_text(), last_epoch(run)
    import yaml

    from pickpoint.models.checkpoints import load_checkpoint_dict

    ckpt = load_checkpoint_dict(weights)  # always a dict (it refuses anything else)
    args = ckpt.get("train_args")
    text = yaml.safe_dump(dict(args), sort_keys=False) if args else "(n/a)"
    results = ckpt.get("train_results") or {}
    last = {k: (v[-1] if isinstance(v, list) and v else v) for k, v in results.items()}
    return text, last
