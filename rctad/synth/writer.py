"""Writes a complete synthetic nuScenes-format dataroot, atomically.

Everything goes into a hidden sibling folder `.<name>.partial-<pid>-<n>` next to `out_dir`; the
tables and `rctad_synth.json` (the completion marker with the set's summary) are written last, and
the folder is renamed onto `out_dir` only when complete, so a killed run never leaves a set that
looks complete. Scenes render in a fork-based process pool of `workers` (the worlds and ground
textures are built once in the parent and shared); results do not depend on the worker count.

Scene names: the default set (10 scenes, a `*-mini` version) uses the real mini scene names, so the
devkit's `mini_train` / `mini_val` splits apply. Every set also writes `<version>/splits.json` with
`synth_train` / `synth_val` (custom split names must differ from the devkit's predefined ones, which
it resolves from its hard-coded lists): for other sizes these are the splits to use.
"""
from __future__ import annotations

import json
import multiprocessing as mp
import os
import re
import shutil
import time
from collections import Counter
from pathlib import Path

import cv2
import numpy as np

from rctad.config import CAMERAS
from rctad.errors import UserError
from rctad.synth.agents import build_scene
from rctad.synth.event_table import EVENTS_FILE, event_rows
from rctad.synth.events import deal_kinds
from rctad.synth.lidar import cast
from rctad.synth.maps import write_maps
from rctad.synth.motion import command_of
from rctad.synth.others import STREAM, add_other_categories
from rctad.synth.render import SceneRenderer, agent_solids, ego_to_global
from rctad.synth.rig import lidar_to_ego
from rctad.utils.io import atomic_write_text
from rctad.synth.tables import annotated, build_tables, data_filename, log_info
from rctad.synth.texture import build_texture
from rctad.synth.world import LOCATIONS, build_world

MINI_SCENES = {  # name -> location, as in nuScenes v1.0-mini
    "scene-0061": "singapore-onenorth", "scene-0103": "boston-seaport", "scene-0553": "boston-seaport",
    "scene-0655": "boston-seaport", "scene-0757": "boston-seaport", "scene-0796": "singapore-queenstown",
    "scene-0916": "singapore-queenstown", "scene-1077": "singapore-hollandvillage",
    "scene-1094": "singapore-hollandvillage", "scene-1100": "singapore-hollandvillage",
}
MINI_VAL = ("scene-0103", "scene-0916")
MARKER = "rctad_synth.json"
JPEG_QUALITY = 90
_STATE: dict = {}


def scene_plan(scenes: int, version: str) -> tuple[list[tuple[str, str]], dict]:
    """[(name, location)] and {"synth_train": [...], "synth_val": [...]}."""
    if scenes == 10 and version.endswith("mini"):
        plan = sorted(MINI_SCENES.items())
        val = list(MINI_VAL)
    else:
        plan = [(f"scene-{i + 1:04d}", LOCATIONS[i % len(LOCATIONS)]) for i in range(scenes)]
        n_val = max(1, scenes // 5)
        val = [n for n, _ in plan[-n_val:]]
    train = [n for n, _ in plan if n not in val] or list(val)
    return plan, {"synth_train": train, "synth_val": val}


def _check(out_dir: Path, scenes, samples_per_scene, image_hw, version, workers, overwrite, seed: int = 0) -> None:
    if seed < 0:
        raise UserError(f"--seed must be a non-negative integer (numpy seeds), got {seed}")
    if not 1 <= scenes <= 9999:
        raise UserError(f"--scenes must be between 1 and 9999, got {scenes}")
    if not 2 <= samples_per_scene <= 1000:
        raise UserError(f"--samples-per-scene must be between 2 and 1000, got {samples_per_scene}")
    if len(image_hw) != 2 or min(image_hw) < 16 or max(image_hw) > 4000:
        raise UserError(f"--image-size must be HxW with sides in 16..4000, got {image_hw}")
    if not re.fullmatch(r"v[0-9A-Za-z.\-_]+", version):
        raise UserError(f"--version must look like v1.0-mini, got '{version}'")
    if workers < 1:
        raise UserError(f"--workers must be >= 1, got {workers}")
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())) and not overwrite:
        raise UserError(f"output folder '{out_dir}' exists and is not empty; remove it or pass --overwrite")


def remove_stale_partials(out_dir: Path) -> list[Path]:
    """Delete the hidden `.NAME.partial-PID-*` / `.NAME.old-PID` folders that a killed writer of
    `out_dir` left beside it (its PID no longer runs); a live writer's folder is left alone."""
    removed = []
    for leftover in out_dir.parent.glob(f".{out_dir.name}.*"):
        tag = leftover.name[len(out_dir.name) + 2:]                  # partial-PID-N | old-PID
        kind, _, rest = tag.partition("-")
        pid = rest.split("-")[0]
        if kind in ("partial", "old") and pid.isdigit() and leftover.is_dir() and not _pid_alive(int(pid)):
            shutil.rmtree(leftover, ignore_errors=True)
            removed.append(leftover)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def rebuild(scenes: int, samples_per_scene: int, seed: int, version: str, textures: bool = True,
            other_categories: bool = True):
    """The in-memory worlds, ground textures (of the locations in use) and scenes of a set, exactly as
    `write_dataset` builds them: (worlds {location: World}, textures {location: GroundTexture}, [Scene]).
    other_categories: add the objects of the categories outside the detection classes (others.py),
    from their own random stream, after every other agent."""
    plan, splits = scene_plan(scenes, version)
    worlds = {loc: build_world(loc, seed) for loc in LOCATIONS}
    kinds = deal_kinds([name for name, _ in plan], splits, seed)
    scene_objs = [build_scene(worlds[loc], i, name, samples_per_scene, np.random.default_rng([seed, i]), kinds[name])
                  for i, (name, loc) in enumerate(plan)]
    if other_categories:
        for i, sc in enumerate(scene_objs):
            add_other_categories(sc, worlds[sc.location], np.random.default_rng([seed, i, STREAM]), annotated(sc))
    for sc in scene_objs:
        _snap_scene(sc)
    used = sorted({s.location for s in scene_objs})
    tex = {loc: _texture(worlds[loc], seed) for loc in used} if textures else {}
    return worlds, tex, scene_objs


def _snap_scene(scene) -> None:
    """Every pose onto the exact.py grids (x, y to 2^-20 m, yaw to 2^-30 rad), in place: the simulation's
    last-bit CPU noise (about 1e-13 m, from numpy's SIMD transcendental loops) then reaches neither the
    tables' 9 decimals nor the pixels, except for a value within that noise of a grid boundary."""
    from rctad.synth.exact import GRID, POS, snap
    def on_grid(poses):
        return np.concatenate([snap(poses[:, :2], POS), snap(poses[:, 2:3], GRID)], axis=1)
    scene.ego = on_grid(scene.ego)
    for a in scene.agents:
        a.poses = on_grid(a.poses)


_TEXTURES: dict = {}


def _texture(world, seed: int):
    """Ground textures are deterministic in (location, seed): keep the last few of this process."""
    key = (world.location, seed)
    if key not in _TEXTURES:
        while len(_TEXTURES) >= 4:
            _TEXTURES.pop(next(iter(_TEXTURES)))
        _TEXTURES[key] = build_texture(world, seed)
    return _TEXTURES[key]


def _render_scene(i: int) -> dict:
    """Worker: write scene i's JPEGs and lidar files; return lidar counts and visibility (T, A)."""
    st = _STATE
    scene = st["scenes"][i]
    world, tex = st["worlds"][scene.location], st["textures"][scene.location]
    hw, root, logfile, ts0 = st["image_hw"], st["root"], st["logfiles"][i], st["timestamps"][i]
    renderer = SceneRenderer(scene, world, tex, hw)
    n_t, n_a = len(scene.ego), len(scene.agents)
    counts, vis = np.zeros((n_t, n_a), np.int64), np.zeros((n_t, n_a))
    l2e = lidar_to_ego()
    gray = cv2.cvtColor(tex.image, cv2.COLOR_RGB2GRAY)

    def ground_intensity(xy):
        c = np.clip((xy[:, 0] * tex.ppm).astype(int), 0, gray.shape[1] - 1)
        r = np.clip(((tex.extent[1] - xy[:, 1]) * tex.ppm).astype(int), 0, gray.shape[0] - 1)
        return gray[r, c] / 255.0 * 60.0

    for k in range(n_t):
        ts = ts0 + k * 500000
        seen, area = np.zeros(n_a + 1), np.zeros(n_a + 1)
        for c, ch in enumerate(CAMERAS):
            areas: dict = {}
            img, mask = renderer.render(k, c, areas)
            ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            (root / data_filename(logfile, ch, ts)).write_bytes(buf.tobytes())
            ids = mask[mask > 0]
            seen += np.bincount(ids, minlength=n_a + 1)[: n_a + 1]
            for ident, a in areas.items():
                area[ident] += a
        vis[k] = np.where(area[1:] > 0, np.minimum(seen[1:] / np.maximum(area[1:], 1), 1.0), 0.0)
        e2g = ego_to_global(scene.ego[k])
        rng = np.random.default_rng([st["seed"], i, k])
        pts, hit = cast(e2g @ l2e, renderer.buildings + agent_solids(scene, k), rng, ground_intensity)
        (root / data_filename(logfile, "LIDAR_TOP", ts)).write_bytes(pts.tobytes())
        counts[k] = np.bincount(hit[hit > 0], minlength=n_a + 1)[1: n_a + 1]
    return {"counts": counts, "visibility": vis}


TABLE_DECIMALS = 9   # nm / 1e-9 of a quaternion: far below any metric, far above a last-bit difference


def _write_json(path: Path, obj) -> None:
    """Tables with every float rounded to TABLE_DECIMALS: numpy's sin / cos / arctan2 round the last bit
    differently on CPUs with and without AVX512 (SIMD dispatch), and the written set must be the same
    bytes on any machine (the shipped model's card records its fingerprint)."""
    atomic_write_text(path, json.dumps(_rounded(obj), indent=None, separators=(",", ":")))


def _rounded(obj):
    if isinstance(obj, float):
        return round(obj, TABLE_DECIMALS) + 0.0   # + 0.0: no "-0.0" for a value that rounds to zero
    if isinstance(obj, dict):
        return {k: _rounded(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v) for v in obj]
    return obj


def summarize(scenes, tables: dict, splits: dict, seconds: float, params: dict) -> dict:
    from rctad.config import COMMANDS, DETECTION_CLASSES
    boxes = Counter(sc.agents[i].cls for sc in scenes for i in annotated(sc) for _ in range(len(sc.ego))
                    if sc.agents[i].cls in DETECTION_CLASSES)
    others = Counter(sc.agents[i].category for sc in scenes for i in annotated(sc) for _ in range(len(sc.ego))
                     if sc.agents[i].cls not in DETECTION_CLASSES)
    cmds = Counter()
    for sc in scenes:
        for k in range(len(sc.ego)):
            c = command_of(sc.ego, k)
            cmds["none (scene end)" if c is None else COMMANDS[c]] += 1
    events = Counter(ev["event"] for sc in scenes for ev in sc.events)
    drawn = Counter(f"{kind}: {outcome}" for sc in scenes for _, kind, outcome in sc.event_log)
    return {"generator": "rctad.synth", "complete": True, **params, "splits": splits,
            "frames_per_event": dict(sorted(events.items())), "events_drawn": dict(sorted(drawn.items())),
            "scenes": len(scenes), "samples": len(tables["sample"]),
            "boxes_per_class": dict(sorted(boxes.items())), "boxes_other_categories": dict(sorted(others.items())),
            "commands": dict(sorted(cmds.items())),
            "seconds": round(seconds, 1)}


def write_dataset(out_dir, *, scenes: int = 10, samples_per_scene: int = 40, image_hw=(900, 1600), seed: int = 0,
                  version: str = "v1.0-mini", workers: int = 2, overwrite: bool = False,
                  other_categories: bool = True) -> Path:
    """Write a synthetic nuScenes-format dataset; returns the dataroot (`out_dir`). other_categories=False
    writes the set without the objects of the categories outside the detection classes (others.py):
    the set as it was before they were added, with every other byte the same."""
    t0 = time.time()
    out_dir = Path(out_dir).expanduser().absolute()
    image_hw = tuple(int(v) for v in image_hw)
    _check(out_dir, scenes, samples_per_scene, image_hw, version, workers, overwrite, seed)
    _, splits = scene_plan(scenes, version)
    worlds, textures, scene_objs = rebuild(scenes, samples_per_scene, seed, version,
                                           other_categories=other_categories)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(out_dir)
    root = out_dir.parent / f".{out_dir.name}.partial-{os.getpid()}-{time.time_ns() % 10**9}"
    try:
        for ch in tuple(CAMERAS) + ("LIDAR_TOP",):
            (root / "samples" / ch).mkdir(parents=True)
        (root / version).mkdir()
        write_maps(root, list(worlds.values()), seed)
        timestamps = [1532402927000000 + i * 3_600_000_000 + seed % 1000 * 1_000_000 for i in range(scenes)]
        _STATE.update(scenes=scene_objs, worlds=worlds, image_hw=image_hw, root=root, seed=seed,
                      textures=textures,
                      logfiles=[log_info(s, i)["logfile"] for i, s in enumerate(scene_objs)], timestamps=timestamps)
        if workers == 1 or scenes == 1:
            results = [_render_scene(i) for i in range(scenes)]
        else:
            with mp.get_context("fork").Pool(min(workers, scenes)) as pool:
                results = pool.map(_render_scene, range(scenes), chunksize=1)
        _check_classes(scene_objs, results, splits)
        tables = build_tables(scene_objs, results, seed, image_hw, timestamps)
        for name, records in tables.items():
            _write_json(root / version / f"{name}.json", records)
        _write_json(root / version / "splits.json", splits)
        _write_json(root / version / EVENTS_FILE, event_rows(scene_objs, results, seed))
        params = {"version": version, "seed": seed, "samples_per_scene": samples_per_scene,
                  "image_hw": list(image_hw), "other_categories": other_categories}
        _write_json(root / MARKER, summarize(scene_objs, tables, splits, time.time() - t0, params))
        if out_dir.exists():
            trash = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
            os.replace(out_dir, trash)
            os.replace(root, out_dir)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.replace(root, out_dir)
    finally:
        _STATE.clear()
        if root.exists():
            shutil.rmtree(root, ignore_errors=True)
    return out_dir


def _check_classes(scenes, results, splits) -> None:
    """Every split holds every class with lidar points (guaranteed by the roadside set; a bug otherwise)."""
    for split, names in splits.items():
        have = set()
        for sc, res in zip(scenes, results):
            if sc.name in names:
                ann = set(annotated(sc))
                have |= {a.cls for i, a in enumerate(sc.agents) if i in ann and res["counts"][:, i].max() > 0}
        from rctad.config import DETECTION_CLASSES
        missing = set(DETECTION_CLASSES) - have
        if missing:
            raise RuntimeError(f"synthetic split {split} lacks classes with lidar points: {sorted(missing)}")


def read_summary(dataroot) -> dict:
    """The completion marker of a set written by `write_dataset` (UserError if absent)."""
    path = Path(dataroot) / MARKER
    if not path.is_file():
        raise UserError(f"'{dataroot}' is not a complete synthetic set (no {MARKER}); write it with `rctad synth`")
    return json.loads(path.read_text())
