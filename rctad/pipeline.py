"""Where the data layer meets training and evaluation: the embedded default dataroot, a split's
records, and the scene-ordered frame streams that `rctad train` and `rctad eval` consume."""
from __future__ import annotations

from pathlib import Path

from rctad.config import Config, DataConfig
from rctad.geometry import BevGrid

DEFAULT_DATAROOT = Path("data") / "nuscenes-synth"


def ensure_dataroot(data_cfg: DataConfig, *, announce: bool = False) -> Path:
    """The configured dataroot, or the embedded synthetic set (written first if it is absent)."""
    if data_cfg.dataroot:
        return Path(data_cfg.dataroot).expanduser()
    root = DEFAULT_DATAROOT
    if not (root / data_cfg.version / "scene.json").is_file():
        from rctad.synth import write_dataset
        if announce:
            print(f"writing the embedded synthetic nuScenes-format set to {root} (once) ...", flush=True)
        write_dataset(root, version=data_cfg.version)
    return root


def bev_grid(cfg: Config) -> BevGrid:
    return BevGrid(range=cfg.data.bev_range, hw=tuple(cfg.data.bev_hw))


def split_records(cfg: Config, dataroot: Path, split: str):
    from rctad.data.build import load_records
    return load_records(dataroot, cfg.data.version, split, cfg.data)
