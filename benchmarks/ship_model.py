"""Card and ship a trained model with the package (rctad/zoo.py): fp16 weights, probe, card, sha256.

    python benchmarks/ship_model.py --checkpoint RUN/final.pt --name tiny-synth \
        --command "rctad train --preset tiny-synth --out runs/tiny-synth" --commit COMMIT \
        --machine "..." [--grid-dir DEMO_OUT] [--summary "..."]
    python benchmarks/ship_model.py --name tiny-synth --grid-dir DEMO_OUT --grid-only \
        --checkpoint - --command - --commit -     # the grid rows of a later demo run, nothing else
    python benchmarks/ship_model.py --name tiny-synth --remeasure --note "..." [--grid-dir DEMO_OUT] \
        --checkpoint - --command - --commit -     # the card measured again on today's data, weights untouched

Steps: (1) fp16 weights into rctad/weights/NAME.pt; (2) `rctad eval` of those fp16 weights on the
embedded default's val split (clean), so the card's metrics are what a user reproduces; (3) the probe
(first val frames) and the model's outputs on it; (4) with --grid-dir, the corruption-grid rows of a
`rctad demo` run on the shipped model; (5) NAME.json and NAME.md. Run it on a quiet machine: it
evaluates once (about a minute on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import torch

from rctad.shipping import add_grid_rows, remeasure_card, ship_model
from rctad.zoo import WEIGHTS_DIR


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--name", required=True)
    ap.add_argument("--command", required=True, help="the exact training command")
    ap.add_argument("--commit", required=True, help="code commit the model was trained at")
    ap.add_argument("--machine", default=f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads")
    ap.add_argument("--train-log", default=None, help="the run's summary.json (steps, wall time)")
    ap.add_argument("--grid-dir", default=None, help="a `rctad demo` output run on the shipped weights")
    ap.add_argument("--grid-only", action="store_true", help="only put --grid-dir's rows into the existing card")
    ap.add_argument("--remeasure", action="store_true",
                    help="measure the existing card again (clean metrics, probe, --grid-dir's rows) on the data its "
                         "config names now; the weights and the training data's fingerprint stay")
    ap.add_argument("--note", default="", help="with --remeasure: why the evaluation data differs from the training data")
    ap.add_argument("--summary", default="")
    ap.add_argument("--out-dir", default=str(WEIGHTS_DIR))
    args = ap.parse_args(argv)
    if args.grid_only:
        card = add_grid_rows(Path(args.out_dir), args.name, Path(args.grid_dir))
        print(f"{args.name}: {len(card['metrics']['grid'])} grid rows from {args.grid_dir}")
        return 0
    if args.remeasure:
        card = remeasure_card(Path(args.out_dir), args.name, note=args.note,
                              grid_dir=Path(args.grid_dir) if args.grid_dir else None)
        print(f"{args.name}: measured again on {card['data']['eval_fingerprint']['sha256']}")
        print(json.dumps(card["metrics"]["clean"], indent=1))
        return 0
    train_info = json.loads(Path(args.train_log).read_text()) if args.train_log else {}
    card = ship_model(Path(args.checkpoint), args.name, Path(args.out_dir), command=args.command, commit=args.commit,
                      machine=args.machine, train_info=train_info, summary=args.summary,
                      grid_dir=Path(args.grid_dir) if args.grid_dir else None)
    print(f"shipped {args.name}: {card['weights']} ({card['bytes'] / 2**20:.1f} MiB), sha256 {card['sha256']}")
    print(json.dumps(card["metrics"]["clean"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
