"""`rctad eval`: run a checkpoint over a split, clean or under a corruption schedule, into a run
directory (docs/interfaces.md §4): config.toml, predictions/, metrics.json, reliability.csv.

The loop plays the split's scenes in order as parallel streams (the model's temporal state carried
and reset at scene starts, exactly as in training), decodes every sample's outputs, writes the
prediction files and then scores them with `score_predictions`, the same code `rctad score` runs:
every number in metrics.json is recomputed from what is on disk. Under torchrun the scenes are
sharded over ranks and the predictions gathered on rank 0, which alone writes and scores; the other
ranks wait for its metrics in a gloo group with a long timeout (rctad.runtime.distributed.object_group:
a full-val devkit TrackingEval can take longer than NCCL's 10-minute watchdog) and return them too.
"""
from __future__ import annotations

import contextlib

import csv
import io
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch


from rctad.config import Config, config_from_dict, to_toml
from rctad.errors import UserError
from rctad.evaluation.decode import DecodeSettings
from rctad.evaluation.outputs import SamplePrediction, decode_sample
from rctad.evaluation.request import EvalRequest, check_probe_arg
from rctad.evaluation.results import RunMetrics
from rctad.runtime.model_io import load_model_for_eval
from rctad.runtime.distributed import gather_to_main, launched_as_main, session, share_from_main, to_device
from rctad.utils.io import atomic_write_json, atomic_write_text

PLANNER_INPUTS = ("camera images, the driving command, and the past ego positions of the last 3 key frames "
                  "in the current ego frame; no CAN-bus ego status and nothing from the future")
CV_PRIOR_NOTE = "; the ego plans are residuals on the constant-velocity extrapolation of those past positions"
EGO_STATUS_NOTE = {"history": "the past ego positions of the last 3 key frames",
                   "velocity": "the last past ego position only (its last 0.5 s displacement)",
                   "none": "no past ego positions"}


def planner_inputs(cfg) -> str:
    """The planner's inputs in words, by `planner.ego_status` and `planner.cv_prior` (metrics.json)."""
    if cfg.planner.ego_status == "history":
        return PLANNER_INPUTS + (CV_PRIOR_NOTE if cfg.planner.cv_prior else "")
    note = EGO_STATUS_NOTE[cfg.planner.ego_status]
    return (f"camera images, the driving command and {note} in the current ego frame; no CAN-bus ego status and "
            f"nothing from the future" + ("; the ego plans are residuals on the constant-velocity extrapolation "
                                          "of the last displacement" if cfg.planner.cv_prior else ""))


RELIABILITY_COLUMNS = ("scene", "frame", "timestamp", "sample_token", "iou", "conf", "entropy", "stability", "clarity",
                       "R", "route", "iters", "corruption", "corrupted")


def evaluate(req: EvalRequest) -> dict:
    """One evaluation (one condition) into `req.out`; returns the metrics dict written there (on every
    rank: rank 0 writes and scores, the others receive its metrics). Rank 0 holds `req.out`'s lock from
    before inference to the end (rctad.utils.rundir), so a second writer is refused at once."""
    from rctad.utils.rundir import exclusive_writer
    with session(req.device) as info:
        if info.is_main:
            check_request(req)
        with exclusive_writer(Path(req.out)) if info.is_main else contextlib.nullcontext():
            metrics = _evaluate(req, info)
        return share_from_main(metrics, info)


PREDICTION_BYTES_PER_SAMPLE = 200_000   # measured 153 kB per sample (300 queries, the embedded set), rounded up


def check_request(req: EvalRequest) -> None:
    """What can be wrong with the request itself, refused before the model loads or a frame runs:
    the planning protocol, the seed, and the output folder (not a file, writable, not another live
    writer's, not an existing run unless `overwrite`)."""
    from rctad.evaluation.planning import resolve_protocol
    from rctad.utils.io import check_writable_dir
    from rctad.utils.rundir import check_run_target

    resolve_protocol(req.planning_protocol)
    check_probe_arg(req.planning_probe, req.corruption, req.images_from)
    if req.seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {req.seed}")
    if launched_as_main():   # under torchrun rank 0 alone writes (and locks) --out: it checks it
        check_writable_dir(Path(req.out), "--out")
        check_run_target(Path(req.out), req.overwrite)


def evaluate_later(req: EvalRequest):
    """`evaluate(req)` with its inference now and its writing and scoring in the worker of an active
    `rctad.evaluation.overlap.overlapped_scoring()` block (inline without one, and under torchrun);
    returns a future of the metrics dict. The grid and the ablation queue their conditions this way."""
    from rctad.evaluation.overlap import done, run_or_submit
    with session(req.device) as info:
        if info.world > 1:
            return done(share_from_main(_evaluate(req, info), info))
        return run_or_submit(finish_evaluation, _infer(req, info))


def _evaluate(req: EvalRequest, info) -> dict:
    pending = _infer(req, info)
    return finish_evaluation(pending) if info.is_main else {}


@dataclass
class PendingEvaluation:
    """What inference leaves for the writing and scoring half (picklable: it may cross to the worker)."""
    req: EvalRequest
    cfg: Config
    dataroot: Path
    split: str
    records: list
    predictions: list[SamplePrediction]
    device: str
    infer_s: float
    probe_plans: dict | None = None   # probe name -> token -> (6, 2) plan (--planning-probe)


def _infer(req: EvalRequest, info) -> PendingEvaluation | None:
    from rctad.pipeline import build_eval_stream, ensure_dataroot, split_records
    from rctad.utils.io import check_free_space
    from rctad.zoo import data_warning

    check_request(req)
    torch.manual_seed(req.seed)
    model, cfg = load_model_for_eval(Path(req.checkpoint), _data_overrides(req), info.device)
    cfg, dataroot = ensure_dataroot(cfg, announce=info.is_main)
    warning = data_warning(Path(req.checkpoint), dataroot, cfg.data.version) if info.is_main else None
    if warning:
        print(warning, flush=True)
    split = req.split or cfg.data.val_split
    records = split_records(cfg, dataroot, split)
    records, hook = _images_from(req, records)
    if info.is_main:   # before inference: a disk that cannot hold this split's predictions is refused
        check_free_space(Path(req.out), len(records) * PREDICTION_BYTES_PER_SAMPLE, "--out")
    stream = build_eval_stream(cfg, dataroot, records, batch_size=req.batch_size, corruption=req.corruption,
                               seed=req.seed, rank=info.rank, world=info.world, hook=hook)
    t0 = time.monotonic()
    predictions = _run_model(model, stream, info.device, DecodeSettings.from_config(cfg))
    predictions = _gather(predictions, info)
    probes = _probe_plans(req, model, cfg, dataroot, records, hook, info) if req.planning_probe else None
    if not info.is_main:
        return None
    return PendingEvaluation(req, cfg, dataroot, split, list(records), predictions, str(info.device),
                             time.monotonic() - t0, probes)


def _probe_plans(req: EvalRequest, model, cfg: Config, dataroot: Path, records, hook, info) -> dict:
    """The frames planned again blind and without ego status (rctad.evaluation.planning_probe)."""
    from rctad.evaluation import planning_probe
    from rctad.pipeline import build_eval_stream
    runs = {"blind_cameras": (records, planning_probe.blind_schedule(req.seed)),
            "no_ego_status": (planning_probe.without_ego_status(records), None)}
    out = {}
    for name, (recs, schedule) in runs.items():
        stream = build_eval_stream(cfg, dataroot, recs, batch_size=req.batch_size, corruption=schedule,
                                   seed=req.seed, rank=info.rank, world=info.world)
        preds = _gather(_run_model(model, stream, info.device, DecodeSettings.from_config(cfg)), info)
        out[name] = {p.sample_token: p.plan for p in preds if p.plan is not None}
    return out


def finish_evaluation(p: PendingEvaluation) -> dict:
    """Write the run directory of an inferred evaluation and score it; returns its metrics dict."""
    from rctad.evaluation.planning import resolve_protocol
    from rctad.evaluation.predictions import write_predictions
    from rctad.evaluation.scoring import score_predictions
    from rctad.model.params import grid_of
    from rctad.utils.rundir import run_directory

    req, cfg, records, predictions = p.req, p.cfg, p.records, p.predictions
    t0 = time.monotonic()
    with run_directory(Path(req.out), req.overwrite) as out:   # staged: `req.out` is never a mix of two runs
        atomic_write_text(out / "config.toml", to_toml(cfg))
        write_predictions(out / "predictions", predictions, records, grid=grid_of(cfg))
        metrics = RunMetrics.from_dict(score_predictions(out / "predictions", records, p.dataroot, cfg.data.version,
                                                         p.split, planning_protocol=resolve_protocol(req.planning_protocol),
                                                         protocols=req.protocols, subset=req.subset))
        if metrics.planning:
            metrics.planning.planner_inputs = planner_inputs(cfg)
        metrics.run = _run_info(req, cfg, p.dataroot, p.split, p.device, p.infer_s + time.monotonic() - t0)
        metrics.reliability = reliability_summary(predictions)
        if p.probe_plans is not None:
            from rctad.evaluation import planning_probe
            clean = {q.sample_token: q.plan for q in predictions if q.plan is not None}
            metrics.extra["perception_dependence"] = planning_probe.dependence(
                clean, p.probe_plans, records, p.dataroot, cfg.data.version)
            if req.subset not in (None, "", "all"):
                from rctad.evaluation.subsets import frame_subset
                tokens = frame_subset(req.subset, records, p.dataroot, cfg.data.version)
                metrics.extra["perception_dependence"]["subset"] = {"name": req.subset, **planning_probe.dependence(
                    clean, p.probe_plans, records, p.dataroot, cfg.data.version, tokens)}
        atomic_write_text(out / "reliability.csv", reliability_csv(predictions, records, corruption_record(req)))
        atomic_write_json(out / "metrics.json", metrics.to_dict())
    return metrics.to_dict()


def _images_from(req: EvalRequest, records):
    """(records, stream hook): unchanged without --images-from, else read from that folder."""
    if req.images_from is None:
        return records, None
    if req.corruption is not None:
        raise UserError("--images-from reads images that are already corrupted; drop --corrupt")
    from rctad.data.images_from import images_from
    return images_from(Path(req.images_from), records)


def corruption_record(req: EvalRequest) -> dict | None:
    """What was done to the images, as metrics.json's run.corruption records it: the schedule's record
    (`Schedule.record`, `NuScenesCLevel.record`), a nuScenes-C level folder's (`images_from.level_record`), or None when clean."""
    if req.corruption is not None:
        return req.corruption.record()
    if req.images_from is not None:
        from rctad.data.images_from import level_record
        return level_record(Path(req.images_from))
    return None


def _data_overrides(req: EvalRequest) -> dict[str, Any]:
    extra = dict(req.overrides)
    if req.dataroot:
        extra["data.dataroot"] = req.dataroot
    if req.version:
        extra["data.version"] = req.version
    return extra


def _run_model(model, stream, device: torch.device, decode: DecodeSettings = DecodeSettings()) -> list[SamplePrediction]:
    """Inference over the stream; encoder outputs come from the active shared cache, if any."""
    from rctad.runtime.encoder_cache import active_cache

    cache = active_cache()
    model.encoder_cache = cache
    try:
        return _predict(model, stream, device, decode)
    finally:
        model.encoder_cache = None
        if cache is not None:
            cache.release(model.encoder)


@torch.no_grad()
def _predict(model, stream, device: torch.device, decode: DecodeSettings) -> list[SamplePrediction]:
    state = model.init_state(stream.batch_size)
    preds: list[SamplePrediction] = []
    frame_of: dict[int, int] = {}
    for batch in stream:
        batch = to_device(batch, device)
        out, state = model(batch, state)
        for b in range(len(batch["sample_token"])):
            if not bool(batch["valid"][b]):
                continue
            frame_of[b] = 0 if bool(batch["is_first"][b]) else frame_of.get(b, 0) + 1
            preds.append(decode_sample(out, batch, b, frame_of[b], decode))
    return preds


def _gather(preds: list[SamplePrediction], info) -> list[SamplePrediction]:
    if info.world == 1:
        return preds
    parts = gather_to_main(preds, info)
    if not info.is_main:
        return []
    merged = [p for part in parts for p in part]
    return sorted(merged, key=lambda p: (p.scene_name, p.frame_index))


def _run_info(req: EvalRequest, cfg: Config, dataroot: Path, split: str, device, wall_s: float) -> dict:
    return {
        "name": req.name or Path(req.out).name, "checkpoint": str(req.checkpoint), "preset": cfg.preset,
        "version": cfg.data.version, "split": split, "seed": req.seed,
        "device": str(device), "corruption": corruption_record(req), "wall_s": round(wall_s, 2),
        "images_from": str(Path(req.images_from).resolve()) if req.images_from is not None else None,
        "dataroot": str(Path(dataroot).resolve()),
        "backbone": f"R{cfg.model.backbone_depth}", "input_hw": list(cfg.data.image_hw),
        "variant": {"rca": cfg.rca.enabled, "filo": cfg.rca.filo, "tau": cfg.rca.tau,
                    "alphas": list(cfg.rca.alphas), "max_iters": cfg.rca.max_iters,
                    "planner": cfg.planner.enabled, "temporal_lstm": cfg.planner.temporal_lstm,
                    "det_seg_head": cfg.model.det_seg_head},
    }


def reliability_summary(preds: list[SamplePrediction]) -> dict:
    routes: dict[str, int] = {}
    for p in preds:
        route = str(p.reliability.get("route", "none"))
        routes[route] = routes.get(route, 0) + 1
    scored = [p for p in preds if p.reliability and _finite(p.reliability.get("R"))]
    if not scored:  # RCA off: no reliability score exists
        return {"mean_R": None, "mean_iters": None, "routes": routes, "auroc": None}
    rows = [p.reliability for p in scored]
    from rctad.evaluation.robustness import reliability_auroc
    corrupted = [any(p.corrupted) for p in scored]
    return {
        "mean_R": float(sum(float(r["R"]) for r in rows) / len(rows)),
        "mean_iters": float(sum(float(r.get("iters", 0)) for r in rows) / len(rows)),
        "routes": routes,
        **routes_by_corruption(scored),
        "auroc": reliability_auroc([float(r["R"]) for r in rows], corrupted),
    }


def routes_by_corruption(scored: list[SamplePrediction]) -> dict:
    """Algorithm 1's routes of the clean and of the corrupted frames, and the share of clean frames
    routed reliable among those that could be routed (a scene's first frame has no history: route "first")."""
    split: dict[str, dict[str, int]] = {"routes_clean": {}, "routes_corrupted": {}}
    for p in scored:
        side = split["routes_corrupted" if any(p.corrupted) else "routes_clean"]
        route = str(p.reliability.get("route", "none"))
        side[route] = side.get(route, 0) + 1
    routable = sum(n for r, n in split["routes_clean"].items() if r != "first")
    share = split["routes_clean"].get("reliable", 0) / routable if routable else None
    return {**split, "clean_reliable_share": share}


def _finite(v) -> bool:
    try:
        return v is not None and math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


def reliability_csv(preds: list[SamplePrediction], records, corruption: dict | None) -> str:
    """One row per evaluated frame: the Eq. 2 cues, R_t, the route, the iterations, the corruption."""
    timestamps = {r.token: r.timestamp for r in records}
    buf = io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(RELIABILITY_COLUMNS)
    name = corruption.get("type", "") if corruption else ""
    for p in preds:
        r = p.reliability
        writer.writerow([p.scene_name, p.frame_index, timestamps.get(p.sample_token, ""), p.sample_token,
                         *(_fmt(r.get(k)) for k in ("iou", "conf", "entropy", "stability", "clarity", "R")),
                         r.get("route", ""), r.get("iters", ""), name, int(any(p.corrupted))])
    return buf.getvalue()


def _fmt(v) -> str:
    return f"{float(v):.5f}" if _finite(v) else ""
