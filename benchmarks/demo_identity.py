"""Same numbers before and after a change to how the demo schedules its evaluations: the demo's chain
for the shipped model on one val scene (grid clean + motion_blur-s4 in bursts:4:10 with RCA on and
off, then the no_filo / no_rca / tau 0.75 / 0.85 ablations, two rows reused as the demo reuses them).

    python benchmarks/demo_identity.py view VIEW                 # a dataroot of symlinks: split val1 = one val scene
    PYTHONPATH=OLD python benchmarks/demo_identity.py run inline VIEW OUT_BEFORE   # OLD: `git archive REV rctad` unpacked
    python benchmarks/demo_identity.py run demo VIEW OUT_AFTER   # inside the demo's cache + scoring-worker blocks
    python benchmarks/demo_identity.py diff OUT_BEFORE OUT_AFTER

`diff` compares every .json / .jsonl / .csv / .npz file: JSON as values, with the run folders' and the
checkpoint's paths and `run.wall_s` taken out; the others byte for byte.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

SCENE = "scene-0916"


def make_view(view: Path) -> None:
    from rctad.pipeline import DEFAULT_DATAROOT
    root = Path(DEFAULT_DATAROOT).resolve()
    (view / "v1.0-mini").mkdir(parents=True)
    for entry in root.iterdir():
        if entry.name != "v1.0-mini":
            os.symlink(entry, view / entry.name)
    for table in (root / "v1.0-mini").glob("*.json"):
        if table.name != "splits.json":
            os.symlink(table, view / "v1.0-mini" / table.name)
    splits = json.loads((root / "v1.0-mini" / "splits.json").read_text())
    (view / "v1.0-mini" / "splits.json").write_text(json.dumps({**splits, "val1": [SCENE]}))


def chain(view: Path, out: Path) -> None:
    from rctad.ablation import no_filo, no_rca, tau_sweep
    from rctad.ablation.run import run_ablation
    from rctad.evaluation.grid import evaluate_grid
    from rctad.evaluation.grid_spec import GridSpec
    from rctad.evaluation.request import EvalRequest
    from rctad.zoo import resolve_checkpoint
    sets = {"data.dataroot": str(view)}
    base = EvalRequest(checkpoint=resolve_checkpoint("tiny-synth-2").path, out=out, split="val1", overrides=sets,
                       device="cpu", overwrite=True)
    spec, tag = GridSpec(corrupt="motion_blur", severities=(4,), frames="bursts:4:10"), "motion_blur-s4"
    evaluate_grid(dataclasses.replace(base, out=out / "grid_rca"), spec)
    evaluate_grid(dataclasses.replace(base, out=out / "grid_no_rca", overrides={**sets, "rca.enabled": False}), spec)
    run_ablation(dataclasses.replace(base, out=out / "ablate", corruption=spec.schedule("motion_blur", 4, 0)),
                 [no_filo(), no_rca(), *tau_sweep([0.75, 0.85])],
                 reuse={"no_rca": out / "grid_no_rca" / tag, "tau_0.85": out / "grid_rca" / tag})


def run(mode: str, view: Path, out: Path) -> None:
    import rctad
    t0, c0 = time.monotonic(), time.process_time()
    if mode == "demo":
        from rctad.evaluation.overlap import overlapped_scoring
        from rctad.runtime.encoder_cache import shared_encoder_outputs
        with shared_encoder_outputs(), overlapped_scoring():
            chain(view, out)
    else:
        chain(view, out)
    print(f"{mode} ({rctad.__file__}): wall {time.monotonic() - t0:.1f} s, main-process CPU "
          f"{time.process_time() - c0:.1f} s, load {os.getloadavg()[0]:.1f}")


def _normalised(obj, root: Path):
    text = json.dumps(obj, sort_keys=True).replace(str(root), "RUN")
    value = json.loads(text)
    run_block = value.get("run") if isinstance(value, dict) else None
    if isinstance(run_block, dict):
        run_block.pop("wall_s", None)
        run_block.pop("checkpoint", None)
    if isinstance(value, dict):
        value.pop("checkpoint", None)
    return value


def diff(a: Path, b: Path) -> int:
    kinds = (".json", ".jsonl", ".csv", ".npz")
    names = {p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.suffix in kinds}
    names_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.suffix in kinds}
    differ = sorted(str(n) for n in names ^ names_b)
    for rel in sorted(names & names_b):
        fa, fb = a / rel, b / rel
        same = (_normalised(json.loads(fa.read_text()), a) == _normalised(json.loads(fb.read_text()), b)
                if rel.suffix == ".json" else fa.read_bytes() == fb.read_bytes())
        if not same:
            differ.append(str(rel))
    print(f"{len(names & names_b)} files compared, {len(differ)} differ or are missing: {differ[:10]}")
    return 1 if differ else 0


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "view":
        make_view(Path(sys.argv[2]))
    elif cmd == "run":
        run(sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4]))
    else:
        sys.exit(diff(Path(sys.argv[2]), Path(sys.argv[3])))
