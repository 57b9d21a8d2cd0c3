"""Re-key simulation records of the pointnet methods to the weights fingerprint of 2026-12-25 (sixth session).

Until then `pcfgrasp.evaluation.experiments.method_fingerprint` hashed a pointnet network's grasp file
together with the package's `default_completion` file, which a pointnet network never loads. Since the default
completion changed, the same pointnet file has a new fingerprint (its grasp file alone), and a resumed
experiment would rerun its trials. This script checks that the records' old fingerprint is that of the given
files (so the trials really are of this network) and rewrites it to the new one; records of other methods are
copied unchanged.

    python scripts/rekey_pointnet_records.py \
        docs/sim/records/single_2026-12-25_table3_support_plane.jsonl.gz \
        --grasp src/pcfgrasp/weights/compact_pointnet_grasp.safetensors \
        --old-completion src/pcfgrasp/weights/compact_on_completion_completion.safetensors \
        --out runs/sim/table3/trials.jsonl
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import sys
from pathlib import Path

POINTNET_METHODS = ("pointnet", "pointnet_scf")


def _digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("records", type=Path, help="trial records (.jsonl or .jsonl.gz)")
    ap.add_argument("--grasp", type=Path, required=True, help="the pointnet grasp weights file")
    ap.add_argument("--old-completion", type=Path, required=True,
                    help="the default_completion file the old fingerprint included")
    ap.add_argument("--out", type=Path, required=True, help="where to append the re-keyed records (.jsonl)")
    args = ap.parse_args(argv)
    old = _digest(args.grasp, args.old_completion)
    new = _digest(args.grasp)
    opener = gzip.open if args.records.suffix == ".gz" else open
    n = {"rekeyed": 0, "copied": 0, "refused": 0}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with opener(args.records, "rt") as src, open(args.out, "a") as dst:
        for line in src:
            r = json.loads(line)
            if r.get("method") in POINTNET_METHODS:
                if r.get("weights_id") != old:
                    n["refused"] += 1  # trials of other weights: not ours to re-key
                    continue
                r["weights_id"] = new
                n["rekeyed"] += 1
            else:
                n["copied"] += 1
            dst.write(json.dumps(r) + "\n")
    print(f"old fingerprint {old} -> {new}: {n} -> {args.out}")
    return 0 if n["rekeyed"] else 1


if __name__ == "__main__":
    sys.exit(main())
