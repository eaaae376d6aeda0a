"""Making a shipped model (rctad/zoo.py): fp16 weights, the probe, and the model card.

- `write_fp16_weights`: a trained checkpoint -> an rctad checkpoint with fp16 floating-point weights
  and the training config only (about half the size, no optimiser or stream state);
- the probe: the network inputs of the first `PROBE_FRAMES` frames of the first val scene, saved beside
  the weights, and the model's outputs on them recorded in the card. `run_probe` replays them through
  the model in stream order; `compare_probe` says whether two probe outputs agree. It lets a test and
  `rctad models --verify` (`verify_shipped`) check the installed weights in seconds, without the dataset;
- `card_markdown`: the card as a short page for people.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from rctad.errors import UserError
from rctad.runtime.checkpoint import atomic_save, load_checkpoint

PROBE_FRAMES = 3
PROBE_KEYS = ("intrinsics", "cam_to_ego", "ego_to_global", "is_first", "valid", "command",
              "ego_history", "ego_history_mask")
PROBE_ATOL = 2e-3   # fp32 on another CPU's kernels moves outputs by ~1e-5; a different weight moves them by far more


def write_fp16_weights(checkpoint: Path, out: Path) -> Path:
    """Trained checkpoint -> weights-only checkpoint with floating tensors in fp16. A model trained on
    the embedded default through its explicit path keeps the embedded default (dataroot ""), so that it
    evaluates from any folder and writes the set where it is absent."""
    import copy

    from rctad.runtime.model_io import weights_record

    from rctad.pipeline import DEFAULT_DATAROOT

    ckpt = load_checkpoint(checkpoint)
    weights = {k: (v.half() if v.is_floating_point() else v) for k, v in ckpt["model"].items()}
    config = copy.deepcopy(ckpt["config"])
    root = config.get("data", {}).get("dataroot")
    if root and Path(root).expanduser().resolve() == DEFAULT_DATAROOT.resolve():
        config["data"]["dataroot"] = ""
    return atomic_save(weights_record(weights, config, ckpt.get("stage"), ckpt.get("step")), out)


def probe_inputs(dataset, frames: int = PROBE_FRAMES) -> dict[str, Any]:
    """The first `frames` records of `dataset` (a rctad.data.frames.FrameDataset in eval order) as
    uint8 network-size images (T, 6, H, W, 3) BGR plus the stacked forward inputs (T, ...)."""
    import numpy as np
    images, items = [], []
    for i in range(frames):
        item, imgs = dataset.frame(i, None, corrupt=False)
        images.append(torch.from_numpy(np.stack(imgs)))                          # (6, H, W, 3) uint8
        items.append(item)
    probe = {k: torch.stack([it[k] for it in items]) for k in PROBE_KEYS}
    probe["images_u8"] = torch.stack(images)                                      # (T, 6, H, W, 3)
    probe["sample_token"] = [it["sample_token"] for it in items]
    return probe


@torch.no_grad()
def run_probe(model, probe: dict[str, Any]) -> list[dict[str, Any]]:
    """Replay the probe frames through `model` (eval mode, one stream) -> per frame: the ten highest
    detection scores, the mean segmentation probability per class, the selected plan (6 x 2) and R_t."""
    from rctad.data.images import normalise
    model.eval()
    state = model.init_state(1)
    outputs = []
    for t in range(probe["images_u8"].shape[0]):
        imgs = [img.numpy() for img in probe["images_u8"][t]]
        batch = {k: probe[k][t:t + 1] for k in PROBE_KEYS}
        batch["images"] = torch.from_numpy(normalise(imgs))[None]                 # (1, 6, 3, H, W)
        batch["sample_token"] = [probe["sample_token"][t]]
        out, state = model(batch, state)
        outputs.append(_summary(out))
    return outputs


def _summary(out: dict) -> dict[str, Any]:
    summary: dict[str, Any] = {"plan": [[round(float(v), 5) for v in xy] for xy in out["plan_selected"][0]]}
    if "det_logits" in out:
        scores = out["det_logits"][0].sigmoid().max(-1).values
        summary["det_top10"] = [round(float(s), 5) for s in scores.sort(descending=True).values[:10]]
    if "seg_logits" in out:
        summary["seg_mean"] = [round(float(p), 5) for p in out["seg_logits"][0].sigmoid().mean((-1, -2))]
    r = out["reliability"][0].get("R_final", math.nan)
    summary["R_final"] = None if r is None or not math.isfinite(float(r)) else round(float(r), 5)
    return summary


def compare_probe(expected: list[dict], actual: list[dict], atol: float = PROBE_ATOL) -> list[str]:
    """Differences larger than `atol` between two probe outputs, one line each (empty: they agree)."""
    if len(expected) != len(actual):
        return [f"probe has {len(actual)} frames, the card {len(expected)}"]
    problems = []
    for t, (e, a) in enumerate(zip(expected, actual)):
        for key in e:
            if key not in a:
                problems.append(f"frame {t}: output '{key}' missing")
                continue
            worst = _max_abs_diff(e[key], a[key])
            if worst > atol:
                problems.append(f"frame {t}: '{key}' differs by {worst:.2e} (tolerance {atol:.0e})")
    return problems


def _max_abs_diff(x, y) -> float:
    if x is None or y is None:
        return 0.0 if x is None and y is None else math.inf
    tx, ty = torch.as_tensor(x, dtype=torch.float64), torch.as_tensor(y, dtype=torch.float64)
    if tx.shape != ty.shape:
        return math.inf
    return float((tx - ty).abs().max()) if tx.numel() else 0.0


CARD_METRICS = {   # card key -> path in metrics.json
    "mAP": ("detection", "mAP"), "NDS": ("detection", "NDS"), "AMOTA": ("tracking", "AMOTA"),
    "mIoU": ("segmentation", "mIoU"), "map_mAP": ("mapping", "mAP"),
    "car_minADE": ("motion", "car", "minADE"), "L2_avg": ("planning", "L2", "avg"),
    "collision_avg": ("planning", "collision", "avg"), "cv_L2_avg": ("planning", "baseline_cv", "L2", "avg"),
    "cv_collision_avg": ("planning", "baseline_cv", "collision", "avg"), "mean_R": ("reliability", "mean_R"),
}


def verify_shipped(name: str, weights_dir: Path | None = None) -> str:
    """sha256 and code version (verified_weights), then the probe frames replayed against the card."""
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.zoo import sha256_file, shipped_dir, shipped_names, verified_weights

    weights_dir = shipped_dir(weights_dir)
    if not str(name).strip():
        raise UserError(f"--verify needs a shipped model's name (shipped: {', '.join(shipped_names(weights_dir)) or 'none'})")
    path, card = verified_weights(name, weights_dir)
    probe_card = card.fields.get("probe") or {}
    probe_path = weights_dir / probe_card.get("inputs", f"{name}.probe.pt")
    if not probe_path.is_file() or sha256_file(probe_path) != probe_card.get("sha256"):
        raise UserError(f"shipped model '{name}': probe file '{probe_path}' is missing or does not match its card; "
                        f"reinstall the package")
    model, _ = load_model_for_eval(path, {}, torch.device("cpu"))
    probe = torch.load(probe_path, map_location="cpu", weights_only=True)
    problems = compare_probe(probe_card.get("outputs") or [], run_probe(model, probe))
    if problems:
        raise UserError(f"shipped model '{name}' does not reproduce its card on the probe frames: {problems[0]}"
                        f"{f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''}")
    return (f"{name}: sha256 {card.sha256[:12]}... verified; {len(probe_card['outputs'])} probe frames match "
            f"the card")


def headline(metrics: dict) -> dict[str, float | None]:
    """The card's metrics of one run: `CARD_METRICS` read from its metrics.json, per-class IoU beside."""
    from rctad.evaluation.results import RunMetrics, dig
    record = RunMetrics.from_dict(metrics)
    out: dict[str, Any] = {}
    for key, path in CARD_METRICS.items():
        value = record.value(*path)
        out[key] = None if value is None else round(value, 4)
    per_class = dig(record.segmentation, "IoU") or {}
    out["IoU"] = {k: round(float(v), 4) for k, v in per_class.items() if v is not None}
    return out


def card_markdown(card: dict) -> str:
    """The card for people: what it is, how it was made, what it scores."""
    t, d, clean = card["training"], card["data"], card["metrics"]["clean"]
    lines = [f"# Model card: {card['name']}", "", card.get("summary", ""), "",
             "| field | value |", "|---|---|",
             f"| weights | `{card['weights']}` ({card['bytes'] / 2**20:.1f} MiB, fp16), sha256 `{card['sha256']}` |",
             f"| training command | `{card['command']}` |",
             f"| code | rctad {card['code_version']}, trained at commit `{card['code_commit']}` |",
             f"| training | {t['steps']} steps in {t['wall_s'] / 60:.0f} min ({t['machine']}) |",
             f"| training data | {d['description']}; splits {d['train_split']} / {d['val_split']} |",
             f"| training data fingerprint | `{d['fingerprint']['sha256']}` ({d['fingerprint']['files']} files) |",
             *_inference_rows(card), *_eval_data_rows(d), "",
             "## Clean val metrics (`rctad eval --checkpoint " + card["name"] + "`)", "",
             "| mAP | NDS | AMOTA | mIoU | map mAP | L2 avg (m) | collision avg (%) | const. velocity L2 / collision |",
             "|---|---|---|---|---|---|---|---|",
             "| " + " | ".join(_fmt(clean.get(k)) for k in ("mAP", "NDS", "AMOTA", "mIoU", "map_mAP", "L2_avg",
                                                            "collision_avg"))
             + f" | {_fmt(clean.get('cv_L2_avg'))} / {_fmt(clean.get('cv_collision_avg'))} |", ""]
    if clean.get("IoU"):
        lines += ["IoU per class: " + ", ".join(f"{k} {_fmt(v)}" for k, v in clean["IoU"].items()), ""]
    grid = card["metrics"].get("grid") or {}
    if grid:
        lines += ["## Under the demo's corruption grid", "",
                  *([card["metrics"]["grid_note"], ""] if card["metrics"].get("grid_note") else []),
                  "| condition | RCA | NDS | mIoU | L2 avg | collision avg | AUROC of 1 - R_t | clean frames reliable |",
                  "|---|---|---|---|---|---|---|---|"]
        for tag, row in grid.items():
            lines.append(f"| {row['condition']} | {row['rca']} | {_fmt(row.get('NDS'))} | {_fmt(row.get('mIoU'))} | "
                         f"{_fmt(row.get('L2_avg'))} | {_fmt(row.get('collision_avg'))} | {_fmt(row.get('auroc'))} | "
                         f"{_fmt(row.get('clean_reliable'))} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def _eval_data_rows(data: dict) -> list[str]:
    """The card's row of the data its metrics were measured on, where that is not the training data."""
    ev = data.get("eval_fingerprint") or data["fingerprint"]
    if ev["sha256"] == data["fingerprint"]["sha256"]:
        return []
    rows = [f"| evaluation data fingerprint | `{ev['sha256']}` ({ev['files']} files) |"]
    if data.get("eval_note"):
        rows += ["", data["eval_note"]]
    return rows


def _inference_rows(card: dict) -> list[str]:
    """The card's row of the config keys `rctad eval` applies to these weights (rctad/zoo.py: inference_settings)."""
    from rctad.zoo import format_inference
    keys = card.get("inference") or {}
    if not keys:
        return []
    how = [c for c in (card.get("inference_calibration"), card.get("seg_threshold_calibration")) if c and c.get("split")]
    splits = sorted({c["split"] for c in how})
    where = (f"; calibrated on {', '.join(splits)} (" + "; ".join(f"`{c['command']}`" for c in how) + ")") if how else ""
    return [f"| inference settings | `{format_inference(keys)}`{where} |"]


def _fmt(v) -> str:
    return "-" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v))


# A `rctad demo` output's grids and their label in the card: RCA on, and its second grid, routing off (tau 0;
# rctad.demo.ROUTING_OFF) or, in a demo output of before, RCA removed.
DEMO_GRIDS = (("grid_rca", "on"), ("grid_routing_off", "routing off (tau 0)"), ("grid_no_rca", "off"))


def grid_rows(grid_dir: Path) -> dict:
    """Rows of the card's grid table from a `rctad demo` output: per condition, each grid it holds."""
    import json
    rows = {}
    for sub, rca in DEMO_GRIDS:
        if not (grid_dir / sub / "grid.json").is_file():
            continue
        grid = json.loads((grid_dir / sub / "grid.json").read_text())
        for tag, cond in grid["conditions"].items():
            m = json.loads((grid_dir / sub / cond["dir"] / "metrics.json").read_text())
            head, rel = headline(m), m.get("reliability") or {}
            rows[f"{tag}/{rca}"] = {"condition": tag, "rca": rca, "NDS": head["NDS"], "mIoU": head["mIoU"],
                                    "L2_avg": head["L2_avg"], "collision_avg": head["collision_avg"],
                                    "auroc": rel.get("auroc"), "clean_reliable": rel.get("clean_reliable_share"),
                                    "routes_corrupted": rel.get("routes_corrupted")}
    return rows


def _measure(weights: Path, out_dir: Path, name: str) -> dict:
    """`rctad eval` of `weights` (clean) on its config's val split, the probe (inputs written to
    NAME.probe.pt, outputs replayed) and the dataroot's fingerprint: what a card records of its data."""
    import tempfile

    from rctad.data.fingerprint import dataroot_fingerprint
    from rctad.data.frames import FrameDataset
    from rctad.evaluation.request import EvalRequest
    from rctad.evaluation.runner import evaluate
    from rctad.runtime.model_io import load_model_for_eval
    from rctad.pipeline import ensure_dataroot, split_records
    from rctad.zoo import sha256_file

    model, cfg = load_model_for_eval(weights, {}, torch.device("cpu"))
    cfg, root = ensure_dataroot(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        clean = evaluate(EvalRequest(checkpoint=weights, out=Path(tmp) / "clean", device="cpu"))
    probe = probe_inputs(FrameDataset(split_records(cfg, root, cfg.data.val_split), root, tuple(cfg.data.image_hw)))
    probe_path = atomic_save(probe, out_dir / f"{name}.probe.pt")
    return {"cfg": cfg, "clean": headline(clean),
            "fingerprint": dataroot_fingerprint(root, cfg.data.version, "all"),
            "probe": {"inputs": probe_path.name, "sha256": sha256_file(probe_path), "tokens": probe["sample_token"],
                      "outputs": run_probe(model, probe)}}


def ship_model(checkpoint: Path, name: str, out_dir: Path, *, command: str, commit: str, machine: str,
               train_info: dict | None = None, summary: str = "", grid_dir: Path | None = None) -> dict:
    """Write NAME.pt (fp16), NAME.probe.pt, NAME.json and NAME.md into `out_dir`; returns the card.
    The card's clean metrics come from `rctad eval` of the fp16 weights on the checkpoint's val split."""
    from rctad import __version__
    from rctad.utils.io import atomic_write_json, atomic_write_text
    from rctad.zoo import sha256_file

    out_dir.mkdir(parents=True, exist_ok=True)
    weights = write_fp16_weights(checkpoint, out_dir / f"{name}.pt")
    m = _measure(weights, out_dir, name)
    cfg = m["cfg"]
    info = dict(train_info or {})
    card = {
        "name": name, "weights": weights.name, "sha256": sha256_file(weights), "bytes": weights.stat().st_size,
        "code_version": __version__, "code_commit": commit, "preset": cfg.preset, "command": command,
        "summary": summary,
        "training": {"steps": " + ".join(str(st.get("step")) for st in info.get("stages", [])) or "?",
                     "wall_s": float(info.get("wall_s", 0.0)), "machine": machine,
                     "stages": info.get("stages", []), "last_losses": info.get("last_losses", {})},
        "data": {"description": "the embedded default (`rctad synth` defaults: seed 0, 10 scenes x 40 samples, "
                                "1600x900)" if not cfg.data.dataroot else f"dataroot {cfg.data.dataroot}",
                 "version": cfg.data.version, "train_split": cfg.data.train_split, "val_split": cfg.data.val_split,
                 "fingerprint": m["fingerprint"], "eval_fingerprint": m["fingerprint"]},
        "metrics": {"clean": m["clean"], "grid": grid_rows(grid_dir) if grid_dir else {}},
        "probe": m["probe"],
    }
    atomic_write_json(out_dir / f"{name}.json", card)
    atomic_write_text(out_dir / f"{name}.md", card_markdown(card))
    return card


def remeasure_card(out_dir: Path, name: str, *, note: str, grid_dir: Path | None = None) -> dict:
    """Measure a shipped model's card again on the data its config names now (the embedded default as
    this code writes it), weights untouched: the clean metrics, the probe (NAME.probe.pt rewritten from
    the current val frames) and, with `grid_dir` (a `rctad demo` run on these weights), the grid rows.
    `data.fingerprint` stays the training data's; `data.eval_fingerprint` becomes the data measured on,
    `data.eval_note` says why they differ. Returns the card."""
    import json

    from rctad.utils.io import atomic_write_json, atomic_write_text
    from rctad.zoo import verified_weights

    weights, _ = verified_weights(name, out_dir)
    card = json.loads((out_dir / f"{name}.json").read_text())
    m = _measure(weights, out_dir, name)
    before = (card["data"].get("eval_fingerprint") or card["data"]["fingerprint"])["sha256"]
    card["data"]["eval_fingerprint"] = m["fingerprint"]
    card["data"]["eval_note"] = note
    card["metrics"]["clean"] = m["clean"]
    if grid_dir is not None:
        card["metrics"]["grid"] = grid_rows(grid_dir)
        card["metrics"].pop("grid_note", None)
    elif card["metrics"].get("grid") and before != m["fingerprint"]["sha256"]:
        card["metrics"]["grid_note"] = (f"Measured on other data (fingerprint `{before[:12]}...`), not measured "
                                        f"again on the evaluation data above.")
    card["probe"] = m["probe"]
    atomic_write_json(out_dir / f"{name}.json", card)
    atomic_write_text(out_dir / f"{name}.md", card_markdown(card))
    return card


def add_grid_rows(out_dir: Path, name: str, grid_dir: Path) -> dict:
    """Put the corruption-grid rows of a `rctad demo` run on the shipped model into its card (NAME.json
    and NAME.md); the weights, probe and clean metrics stay as carded. Returns the card."""
    import json

    from rctad.utils.io import atomic_write_json, atomic_write_text

    card = json.loads((out_dir / f"{name}.json").read_text())
    card["metrics"]["grid"] = grid_rows(grid_dir)
    atomic_write_json(out_dir / f"{name}.json", card)
    atomic_write_text(out_dir / f"{name}.md", card_markdown(card))
    return card


def set_inference_keys(card_path: Path, keys: dict[str, Any], calibration_field: str, calibration: dict) -> None:
    """Put config keys that `rctad eval` applies to a shipped model (its card's `inference`, rctad/zoo.py)
    into the card beside those already there, with the record of how they were calibrated under
    `calibration_field` (benchmarks/calibrate_nms.py, calibrate_seg.py); measure the card again after."""
    import json

    from rctad.utils.io import atomic_write_json

    card = json.loads(card_path.read_text())
    card["inference"] = {**card.get("inference", {}), **keys}
    card[calibration_field] = calibration
    atomic_write_json(card_path, card)
