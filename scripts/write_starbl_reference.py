"""Write the shipped StarBL-YOLO's regression reference for tests/pipeline/test_methods.py.

    python scripts/write_starbl_reference.py

The results (``HarvestResult`` documents) of ``HarvestPerception("default")`` on the first 8
frames of generator seed 1, to ``tests/pipeline/data/starbl_reference_v2.json``. Rerun it only
when the shipped weights change on purpose (``make default-model``), and say so in the commit.
"""

from __future__ import annotations

import json
from pathlib import Path

from pickpoint.data.synth import SceneGenerator
from pickpoint.pipeline import HarvestPerception

DATA = Path(__file__).resolve().parents[1] / "tests" / "pipeline" / "data"
OUT = DATA / "starbl_reference_v2.json"


def main() -> None:
    gen = SceneGenerator(seed=1)
    perceive = HarvestPerception("default")
    docs = [perceive(gen.frame(i).rgbd_frame()).to_dict() for i in range(8)]
    OUT.write_text(json.dumps(docs, indent=1) + "\n")
    n = sum(len(d["targets"]) for d in docs)
    print(f"wrote {OUT} ({n} targets, backend {perceive.backend})")


if __name__ == "__main__":
    main()
