"""Record the per-file reference digests of a synthetic set in the package (what `rctad synth --check`
compares with). By default it writes the default set (10 scenes x 40 samples at 1600x900, seed 0,
v1.0-mini: about 10 minutes on 2 cores) into a temporary folder, or uses --dataroot, an existing set:

    python benchmarks/record_digests.py [--dataroot DIR] [--workers 2] [--reference-dir DIR]

The reference goes to rctad/synth/reference_digests/<parameters>.json (--reference-dir or
RCTAD_REFERENCE_DIGESTS: elsewhere). Run it again whenever the world, rendering or tables change on
purpose, and commit the JSON with that change.
"""
from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from rctad.synth import write_dataset
from rctad.synth.digests import write_reference


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dataroot", help="an existing set written by `rctad synth` (default: write the default set)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--reference-dir", help="where to write the reference (default: the package's folder)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="rctad-digests-") as tmp:
        root = Path(args.dataroot) if args.dataroot else write_dataset(Path(tmp) / "set", workers=args.workers)
        path = write_reference(root, args.reference_dir)
        print(f"recorded {len(json.loads(path.read_text())['files'])} file digests of {root} in {path}")


if __name__ == "__main__":
    main()
