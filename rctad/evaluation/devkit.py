"""Running the unmodified nuscenes-devkit evaluators on any split of any dataroot.

What the installed devkit 1.2.0 does (read from nuscenes/eval/{detection,tracking}/evaluate.py,
nuscenes/eval/common/loaders.py, nuscenes/utils/splits.py):

* `DetectionEval` / `TrackingEval` take `eval_set`. A name that `create_splits_scenes()` knows
  (train, val, test, mini_train, mini_val, train_detect, train_track) is a *predefined* split: its
  scene names are hard-coded, and `load_gt` asserts the version (mini_* need a version ending in
  "mini", train/val/train_* one ending in "trainval", test one ending in "test"). Any other name is a
  *custom* split, read from `<dataroot>/<version>/splits.json` (`get_samples_of_custom_split`); a
  predefined name is never looked up there.
* Both then assert that the submission's sample tokens equal the split's exactly.
* An all-empty submission crashes `filter_eval_boxes` ("Invalid box type: None").

The toolkit's data layer (`rctad.data.nusc.available_splits`) lets `splits.json` override a predefined
name too. So the split the devkit would score can differ from the one the records came from (a
`splits.json` that redefines `mini_val`; a synthetic `val` under a `v1.0-mini` version). We use the
devkit's own split when it matches ours, and otherwise give the devkit a *view* of the dataroot: a
temporary folder whose tables, maps and sample folders are symlinks to the real ones, plus a
`splits.json` holding one custom split (our scenes under an alias name). The GT loader then runs its
custom-split path over exactly our scenes; nothing in the devkit is patched. The submission is
completed with an empty list for every split sample it lacks (and loses samples outside the split),
so the all-samples check always holds; the counts are reported.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from rctad.errors import UserError

_VERSION_SUFFIX = {"train": "trainval", "val": "trainval", "train_detect": "trainval",
                   "train_track": "trainval", "mini_train": "mini", "mini_val": "mini", "test": "test"}
ALIAS_PREFIX = "rctad_eval_"


@dataclass
class DevkitSplit:
    """Where and under which name the devkit scores our split."""

    dataroot: str               # the real dataroot, or the temporary view
    version: str
    eval_set: str               # the split name passed to the devkit
    sample_tokens: list[str]    # every sample of the split (the devkit's all-samples set)
    via_view: bool              # True when a temporary view with an alias split is used


def our_split_scenes(dataroot: str, version: str, split: str) -> list[str]:
    """Scene names of `split` as the toolkit's data layer defines it."""
    from rctad.data.nusc import available_splits
    splits = available_splits(dataroot, version)
    if split not in splits:
        raise UserError(f"unknown split '{split}' for {version}; valid: {', '.join(sorted(splits))}")
    return list(splits[split])


def devkit_scenes(split: str, version: str) -> list[str] | None:
    """Scenes the devkit would use for a predefined `split` under `version`; None if it would refuse
    (wrong version) and for custom names (which it reads from splits.json like we do)."""
    from nuscenes.utils.splits import create_splits_scenes
    if split not in _VERSION_SUFFIX or not version.endswith(_VERSION_SUFFIX[split]):
        return None
    return list(create_splits_scenes()[split])


def split_sample_tokens(nusc, scene_names: list[str]) -> list[str]:
    wanted = set(scene_names)
    scene_name = {s["token"]: s["name"] for s in nusc.scene}
    return [s["token"] for s in nusc.sample if scene_name[s["scene_token"]] in wanted]


def _make_view(dataroot: Path, version: str, alias: str, scenes: list[str], tmp: Path) -> Path:
    """A folder that reads as the same dataset, with `alias` as its only custom split."""
    view = tmp / "dataroot"
    (view / version).mkdir(parents=True)
    for entry in dataroot.iterdir():
        if entry.name != version:
            os.symlink(entry.resolve(), view / entry.name)
    for table in (dataroot / version).glob("*.json"):
        if table.name != "splits.json":
            os.symlink(table.resolve(), view / version / table.name)
    (view / version / "splits.json").write_text(json.dumps({alias: scenes}))
    return view


@contextlib.contextmanager
def devkit_split(dataroot: str, version: str, split: str) -> Iterator[tuple[DevkitSplit, object]]:
    """Yield the DevkitSplit and a devkit `NuScenes` object opened on its dataroot."""
    from rctad.data.nusc import open_nuscenes
    ours = our_split_scenes(dataroot, version, split)
    nusc = open_nuscenes(dataroot, version)
    present = {s["name"] for s in nusc.scene}
    theirs = devkit_scenes(split, version)
    custom = split not in _VERSION_SUFFIX
    tokens = split_sample_tokens(nusc, ours)
    if not tokens:
        raise UserError(f"split '{split}' has no samples in {dataroot}/{version}; pick a split whose scenes exist")
    if custom or (theirs is not None and set(theirs) & present == set(ours) & present):
        yield DevkitSplit(str(dataroot), version, split, tokens, False), nusc
        return
    with tempfile.TemporaryDirectory(prefix="rctad_devkit_") as tmp:
        alias = ALIAS_PREFIX + split
        view = _make_view(Path(dataroot).resolve(), version, alias, ours, Path(tmp))
        view_nusc = open_nuscenes(view, version)
        yield DevkitSplit(str(view), version, alias, tokens, True), view_nusc


def complete_submission(submission: dict, tokens: list[str]) -> tuple[dict, int, int]:
    """Restrict `submission["results"]` to `tokens`, adding [] for the ones it lacks.

    Returns (submission, number of samples added empty, number of samples dropped)."""
    results = submission.get("results", {})
    wanted = set(tokens)
    added = sum(1 for t in tokens if t not in results)
    dropped = sum(1 for t in results if t not in wanted)
    out = dict(submission)
    out["results"] = {t: list(results.get(t, [])) for t in tokens}
    return out, added, dropped


def count_boxes(submission: dict) -> int:
    return sum(len(v) for v in submission.get("results", {}).values())


def write_submission(submission: dict, folder: str) -> str:
    path = os.path.join(folder, "submission.json")
    with open(path, "w") as f:
        f.write(json.dumps(submission))   # the bytes json.dump writes, from the C encoder
    return path


@contextlib.contextmanager
def quiet(what: str) -> Iterator[None]:
    """Swallow the devkit's progress bars and prints; its input assertions become one-line UserErrors."""
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    except AssertionError as err:
        raise UserError(f"the devkit rejected the {what}: {err or 'assertion failed'}; check the submission "
                        f"format (docs/interfaces.md section 3)") from None


def finite_or_none(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if v == v and v not in (float("inf"), float("-inf")) else None
