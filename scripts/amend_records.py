"""Add to held-out keyframe records the metrics they lack (recorded before the metric existed),
recomputed from the runs' checkpoints on this machine. A record is amended only when every metric it
already has comes out the same (``RunRecords.amend_offline``); records whose checkpoint is not here
are listed and left as they are.

    SPATIALACTOR_WEIGHTS=benchmarks/weights OMP_NUM_THREADS=1 .venv/bin/python scripts/amend_records.py \\
        --records benchmarks/results/runs/cpu --runs runs --heldout data/replayable-pv1-heldout
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--records", type=Path, required=True, help="a run-records directory (reproduce --records)")
    parser.add_argument("--runs", type=Path, required=True, help="the runs directory the records' runs trained in")
    parser.add_argument("--heldout", type=Path, required=True, help="the held-out demos the records were measured on")
    args = parser.parse_args(argv)

    import torch

    from spatialactor_core.catalog import Catalog
    from spatialactor_core.checkpoints import load_policy
    from spatialactor_core.data.dataset import KeyframeDataset
    from spatialactor_core.experiments.records import RunRecords
    from spatialactor_core.offline import OFFLINE_METRICS, keyframe_errors

    torch.set_num_threads(1)
    catalog = Catalog.discover()
    records = RunRecords(args.records)
    recipe = KeyframeDataset(args.heldout).recipe[:8]
    todo = []
    for path in sorted(args.records.glob("*/offline-*.json")):
        record = json.loads(path.read_text())
        if all(k in record for k in OFFLINE_METRICS):
            continue
        if not path.stem.endswith(f"-r{recipe}"):
            print(f"{path}: other held-out demos than {args.heldout} (r{recipe}), skipped")
            continue
        prov = record["provenance"]
        checkpoint = args.runs / prov["run_dir"] / "checkpoints" / f"step-{int(prov['steps']):07d}"
        if not checkpoint.is_dir():
            print(f"{path}: no checkpoint {checkpoint} on this machine, skipped")
            continue
        todo.append((path, record["noise"], checkpoint))
    for i, (path, noise, checkpoint) in enumerate(todo, 1):
        policy = load_policy(checkpoint, catalog.components, catalog.resolve_weights)
        dataset = KeyframeDataset(args.heldout, views=policy.config.model.views)
        errors = keyframe_errors(policy, dataset, None if noise == "none" else noise)
        added = records.amend_offline(path, errors)
        print(f"[{i}/{len(todo)}] {path.parent.name}/{path.name}: added {', '.join(added) or 'nothing'}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
