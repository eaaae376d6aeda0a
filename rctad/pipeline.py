"""Where the data layer meets training and evaluation: the embedded default dataroot, a split's
records, and the scene-ordered frame streams that `rctad train` and `rctad eval` consume."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rctad.config import Config

if TYPE_CHECKING:
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.corruptions.schedule import Schedule

DEFAULT_DATAROOT = Path("data") / "nuscenes-synth"


EMBEDDED = {"version": "v1.0-mini", "train_split": "mini_train", "val_split": "mini_val"}


def ensure_dataroot(cfg: Config, *, announce: bool = False) -> tuple[Config, Path]:
    """(the config the data is read with, the dataroot): the configured dataroot, or the embedded
    synthetic set (written first if it is absent). `cfg` itself is left as it is.

    The embedded set is mini-sized in the v1.0-mini layout with the mini scene names, so without a
    dataroot the returned config has the version and splits of mini whatever the preset says (a
    preset's v1.0-trainval names the real dataset)."""
    if cfg.data.dataroot:
        return cfg, Path(cfg.data.dataroot).expanduser()
    cfg = cfg.with_overrides({f"data.{key}": value for key, value in EMBEDDED.items()})
    root = DEFAULT_DATAROOT
    if not (root / cfg.data.version / "scene.json").is_file():
        from rctad.synth import write_dataset
        if announce:
            print(f"writing the embedded synthetic nuScenes-format set to {root} (once) ...", flush=True)
        write_dataset(root, version=cfg.data.version)
    return cfg, root


def split_records(cfg: Config, dataroot: Path, split: str):
    from rctad.data.build import load_records
    return load_records(dataroot, cfg.data.version, split, cfg.data)


def build_train_stream(cfg: Config, dataroot: Path, *, rank: int = 0, world: int = 1, records=None):
    """The training split (`records`, else loaded) as `cfg.train.batch_size` shuffled scene streams per
    rank (endless)."""
    from rctad.data.loader import SceneStreamLoader
    if records is None:
        records = split_records(cfg, dataroot, cfg.data.train_split)
    return SceneStreamLoader(records, dataroot, tuple(cfg.data.image_hw), cfg.train.batch_size, shuffle=True,
                             seed=cfg.train.seed, rank=rank, world=world, num_workers=cfg.data.num_workers)


class EvalStream:
    """One pass over a split's scenes in order, `batch_size` streams per rank."""

    def __init__(self, loader, batch_size: int):
        self.loader, self.batch_size = loader, batch_size

    def __iter__(self):
        return self.loader.one_epoch()


def build_eval_stream(cfg: Config, dataroot: Path, records, *, batch_size: int = 1,
                      corruption: Schedule | NuScenesCLevel | None = None,
                      seed: int = 0, rank: int = 0, world: int = 1, hook=None) -> EvalStream:
    """Scenes in order (no shuffle), with the corruption schedule applied in the data layer's hook
    (or the given `hook`, e.g. `rctad.data.images_from.ManifestFlags`). The schedule's own seed
    makes the corrupted images; `seed` only names the stream order. A nuScenes-C level corrupts the
    stored images as the export does (`rctad.data.stored_corrupt`)."""
    from rctad.corruptions.nuscenes_c import NuScenesCLevel
    from rctad.data.corrupt import schedule_stream
    from rctad.data.loader import SceneStreamLoader
    from rctad.data.stored_corrupt import StoredImageCorruption
    if hook is None and isinstance(corruption, NuScenesCLevel):
        hook = StoredImageCorruption(corruption, records, dataroot)
    elif hook is None and corruption is not None:   # record faults (lag, extrinsic) change the records first
        records, hook = schedule_stream(corruption, records)
    loader = SceneStreamLoader(records, dataroot, tuple(cfg.data.image_hw), batch_size, shuffle=False, seed=seed,
                               rank=rank, world=world, num_workers=cfg.data.num_workers, corrupt=hook)
    return EvalStream(loader, batch_size)
