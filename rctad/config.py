"""One dataclass config for the whole toolkit: presets, TOML files and `--set key=value` overrides.

Presets live in rctad/presets.py: `tiny` (CPU demo and tests), `t` (RCT-AD-T, ResNet-50, 256x704) and
`l` (RCT-AD-L, ResNet-101, 512x1408). Paper settings (Section IV-B): T_plan = 6, T_mot = 12,
motion history 6, planning history 3, RCA queue K = 6, tau = 0.85,
alphas (0.25, 0.30, 0.15, 0.20, 0.10), AdamW lr 1e-4, wd 1e-3, cosine, two stages.

Keys are dotted section paths (`rca.tau`, `train.lr`); an unknown key raises `ConfigError`
naming the key and the valid ones, so a typo never silently does nothing. Code passes typed values
(`build_config(preset, overrides={"rca.tau": 0.75})`, `cfg.with_overrides({...})`); `key=value`
strings are parsed only at the edge, by `parse_sets` (the CLI's `--set`) and the TOML loader.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Iterable, Mapping

from rctad.errors import UserError
from rctad.presets import PRESET_VALUES, PRESETS

CAMERAS = (
    "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT",
    "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT",
)
DETECTION_CLASSES = (
    "car", "truck", "construction_vehicle", "bus", "trailer",
    "barrier", "motorcycle", "bicycle", "pedestrian", "traffic_cone",
)
TRACKING_CLASSES = ("bicycle", "bus", "car", "motorcycle", "pedestrian", "trailer", "truck")
SEG_CLASSES = ("drivable_area", "ped_crossing", "walkway", "divider", "vehicle", "pedestrian")
MAP_CLASSES = ("ped_crossing", "divider", "boundary")
COMMANDS = ("turn_right", "turn_left", "go_straight")  # index order as in VAD / SparseDrive


class ConfigError(UserError, ValueError):
    """A config key or value that the user must fix (reported as one line, exit 2)."""


@dataclass
class DataConfig:
    dataroot: str = ""              # empty: the embedded synthetic set (written if absent)
    version: str = "v1.0-mini"
    train_split: str = "mini_train"
    val_split: str = "mini_val"
    image_hw: tuple[int, int] = (128, 352)  # network input (H, W): resize to width W, keep the bottom H rows
    bev_range: float = 51.2         # metres, square grid over [-range, +range] in the ego frame
    bev_hw: tuple[int, int] = (50, 50)
    map_range_xy: tuple[float, float] = (30.0, 15.0)  # vector map: |x| longitudinal, |y| lateral
    map_points: int = 20
    motion_steps: int = 12          # T_mot: agent futures at 2 Hz (6 s)
    plan_steps: int = 6             # T_plan: ego futures at 2 Hz (3 s)
    plan_history: int = 3           # T_p2p: past ego frames fed to the planner
    motion_history: int = 6         # T_m2m: past instance frames fed to motion prediction
    num_workers: int = 0
    cache_dir: str = ""             # empty: <dataroot>/.rctad_cache


@dataclass
class ModelConfig:
    backbone_depth: int = 18
    pretrained: str = ""            # path to a torchvision-format ResNet state_dict (local file)
    norm_eval: bool = False         # BatchNorm uses running statistics while training (frozen BN)
    embed: int = 128                # C: BEV and query embedding width
    fpn_levels: int = 1             # how many FPN outputs the BEV encoder samples
    feature_stride: int = 8         # finest FPN level the encoder samples: 8 (ResNet layer2 on) or 4 (layer1 on)
    bev_heights: tuple[float, ...] = (0.0, 0.9, 1.8)  # pillar reference heights (m, ego z: ground, mid, roof)
    encoder_layers: int = 1
    encoder_points: int = 4         # deformable sampling offsets per reference point
    num_queries: int = 100          # detection queries (seeded from the heatmap top-k)
    decoder_layers: int = 2
    num_map_queries: int = 30
    max_instances: int = 64         # instance memory capacity per stream (tracking)
    track_score_decay: float = 0.6
    track_new_threshold: float = 0.3
    motion_modes: int = 6
    plan_modes: int = 6
    det_seg_head: bool = True       # Table VI: Detection and Segmentation Head on/off (off: no det/seg/track/motion outputs)
    heads: int = 8
    activation_checkpointing: bool = False  # training: recompute backbone and BEV-encoder activations in backward (docs/memory.md)


@dataclass
class DecodeConfig:
    """How predictions are read off the model's outputs at inference (no model module reads these; a
    shipped model's card sets its calibrated values): rctad.evaluation.decode.DecodeSettings."""
    det_nms_radii: tuple[float, ...] = ()  # class-wise circle NMS radii (m), 1 or 10 values; empty: none (rctad/evaluation/nms.py)
    seg_thresholds: tuple[float, ...] = ()  # BEV mask: prob > t, 1 or 6 values in (0, 1); empty: 0.5 (evaluation/seg_threshold.py)


@dataclass
class RCAConfig:
    enabled: bool = True            # Table VI/VII: RCA on/off
    filo: bool = True               # Table VII: FILO short-term buffer on/off
    tau: float = 0.85               # reliability threshold (Table VIII)
    alphas: tuple[float, float, float, float, float] = (0.25, 0.30, 0.15, 0.20, 0.10)
    max_iters: int = 3              # K_r, bounded meta-update iterations
    capacity: int = 6               # K, short-term buffer size
    bank_size: int = 6              # long-term bank entries (frames)
    decay_beta: float = 0.5         # w = exp(-beta * age)
    topk_conf: int = 10             # Conf_t: mean of the top-k detection scores
    straight_through: bool = True   # training only: a fallback frame passes the gradient to f_t (value unchanged)
    route_in_stage1: bool = False   # stage-1 training routes every frame as reliable (RCA.warming_up)
    # Departures from the paper, each one switch away from its form (docs/paper-to-code.md):
    conf_cue: str = "decisive"      # Conf_t: "decisive" |2p - 1| at the top-k peaks; "mean": mean score p (paper)
    calibrate_cues: bool = True     # cues through the two-point calibration (cues.calibrate_cues); off: as computed (paper)
    attention_input: str = "accepted"  # Eq. 8 CA(F_fused, x): x = "accepted" f~_t; "raw": the encoder's f_t (paper)
    fallback_reliability: str = "source"  # R a fallback frame enters the bank with: "source" (its history's R_m*),
                                          # "frame" (the frame's own R_t < tau), "skip" (not stored); paper: not said
    maintain_reliable_frames: bool = True  # Algorithm 1 step 4 on every frame; off: only on the meta-update path (paper)


@dataclass
class PlannerConfig:
    enabled: bool = True            # Table VI: Temporal Trajectory Planner on/off
    temporal_lstm: bool = True      # Eq. 9 LSTM on/off (off: a linear projection)
    gnn_layers: int = 1
    gnn_residual: bool = True       # Z = H + GNN(H) around Eq. 10 (off: Z = GNN(H); planner.py says why)
    cv_prior: bool = True           # ego plans = constant-velocity extrapolation of the history + learned residual
    ego_status: str = "history"     # what the planner reads of the past ego positions: history (the last 3),
                                    # velocity (the last one only), none (nothing: the paper's Eq. 9-10 inputs)
    agent_set: bool = False         # the ego node also reads the most confident detections' boxes as a set
                                    # (rctad/model/planner/agent_set.py; ours, not in the paper)
    num_motion_states: int = 3      # Psi_stat classes: stopped, cruising, changing speed (rule in planning_loss.py)


@dataclass
class LossConfig:
    det: float = 1.0
    det_heatmap: float = 1.0
    det_2d: float = 0.0             # perspective (image-plane) heatmap auxiliary, not in the paper (perspective_head.py)
    seg: float = 1.0
    seg_pos_weight: tuple[float, ...] = (1.0,) * len(SEG_CLASSES)  # BCE weight of the positive cells, per SEG_CLASSES entry
    map: float = 0.5
    motion: float = 0.5
    plan: float = 1.0
    mem: float = 0.1
    plan_cls: float = 0.5           # lambda_cls of Eq. 12
    plan_reg: float = 1.0           # lambda_reg
    plan_stat: float = 0.2          # lambda_stat


@dataclass
class TrainConfig:
    stage: int = 0                  # 0: both stages in turn; 1: perception only; 2: end to end
    lr: float = 1e-4
    weight_decay: float = 1e-3
    backbone_lr_mult: float = 0.1
    stage2_perception_lr_mult: float = 1.0   # stage 2: lr factor of encoder and perception heads (not the planner, RCA)
    cue_reference_quantile: float = 0.05     # RCA cue calibration after a stage: clean reference = this goodness quantile
    frozen_encoder_cache_gib: float = 8.0    # a stage with a frozen encoder keeps its outputs (LRU, on the device); 0: off
    warmup_steps: int = 50          # linear warm-up at the start of each stage (at most a fifth of it)
    lr_floor: float = 0.01          # the cosine ends at this fraction of the lr
    one_cosine: bool = False        # one warm-up + cosine over both stages; off: a fresh one per stage
    decay_norms_biases: bool = False  # weight decay on 1-D parameters (norms, biases) too; off: none on them
    grad_clip: float = 35.0
    accumulate: int = 1
    batch_size: int = 2             # parallel scene streams per rank (derived when global_batch > 0)
    global_batch: int = 0           # >0: streams over all ranks and accumulation steps; per rank = global / (ranks x accumulate)
    stage1_steps: int = 300         # derived when stage1_epochs > 0
    stage2_steps: int = 300
    stage1_epochs: int = 0          # >0: stage 1 runs this many epochs of the training split (rctad/train/plan.py)
    stage2_epochs: int = 0
    memory_check: bool = True       # refuse before the first step when the estimate exceeds free memory (rctad/train/memory.py)
    time_budget_s: float = 0.0      # 0: no budget
    amp: bool = True                # on CUDA (bf16 where supported, else fp16)
    amp_cpu: bool = False           # bf16 autocast on CPU too (fast where the CPU has AVX512-BF16 / AMX)
    ckpt_every: int = 100
    init_from: str = ""             # weights to start from (e.g. a stage1.pt for `--stage 2`); not a resume
    snapshot_every: int = 0         # >0: also keep the weights every N steps as snapshots/stage{s}_step{N}.pt
    log_every: int = 10
    seed: int = 0
    precise_bn: bool = True         # BatchNorm statistics recomputed over the split after a stage (not in the paper)
    bn_frames: int = 64             # training key frames that pass plays (rctad/train/precise_bn.py)
    calibration_frames: int = 48    # training key frames each RCA calibration pass plays: clean, then each fault (calibrate.py)
    fit_alphas: bool = True         # after a stage, fit the Eq. 2 weights on training frames (alpha_fit.py); off: rca.alphas


@dataclass
class Config:
    preset: str = "tiny"
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    decode: DecodeConfig = field(default_factory=DecodeConfig)
    rca: RCAConfig = field(default_factory=RCAConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_overrides(self, values: Mapping[str, Any]) -> "Config":
        """A validated copy with `values` ({"rca.tau": 0.75, ...}) applied; `self` is left as it is."""
        cfg = copy.deepcopy(self)
        for key, value in values.items():
            set_value(cfg, key, value)
        validate(cfg)
        return cfg


MOVED_KEYS = {"model.det_nms_radii": "decode.det_nms_radii", "model.seg_thresholds": "decode.seg_thresholds"}


def _section_and_field(cfg: Config, key: str) -> tuple[Any, dataclasses.Field]:
    if key in MOVED_KEYS:
        raise ConfigError(f"config key '{key}' is now '{MOVED_KEYS[key]}'; use --set {MOVED_KEYS[key]}=...")
    parts = key.split(".")
    if len(parts) != 2:
        raise ConfigError(f"config key '{key}' must look like section.name (e.g. rca.tau)")
    section_name, name = parts
    sections = {f.name for f in fields(cfg) if dataclasses.is_dataclass(getattr(cfg, f.name))}
    if section_name not in sections:
        raise ConfigError(f"unknown config section '{section_name}' in '{key}'; valid: {', '.join(sorted(sections))}")
    section = getattr(cfg, section_name)
    by_name = {f.name: f for f in fields(section)}
    if name not in by_name:
        raise ConfigError(f"unknown config key '{key}'; valid in [{section_name}]: {', '.join(by_name)}")
    return section, by_name[name]


def _coerce(value: Any, current: Any, key: str) -> Any:
    """Turn a TOML value or a `--set` string into the type of the current value."""
    try:
        if isinstance(current, bool):
            if isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if isinstance(current, tuple):
            items = value.split(",") if isinstance(value, str) else list(value)
            kind = type(current[0]) if current else float
            return _finite(tuple(kind(x) for x in items), key)
        if isinstance(current, (int, float, str)) and not isinstance(value, type(current)):
            return _finite(type(current)(value), key)
        return _finite(value, key)
    except ConfigError:
        raise
    except (TypeError, ValueError):
        raise ConfigError(f"config key '{key}' needs a value like {current!r}, got {value!r}") from None


def _finite(value: Any, key: str) -> Any:
    """NaN and inf are no setting of this config: refused here, not found as a NaN loss later."""
    values = value if isinstance(value, tuple) else (value,)
    if any(isinstance(v, float) and not math.isfinite(v) for v in values):
        raise ConfigError(f"config key '{key}' must be a finite number, got {value!r}")
    return value


def set_value(cfg: Config, key: str, value: Any) -> None:
    section, f = _section_and_field(cfg, key)
    setattr(section, f.name, _coerce(value, getattr(section, f.name), key))


def build_config(preset: str = "tiny", toml_path: str | Path | None = None,
                 overrides: Mapping[str, Any] | None = None) -> Config:
    """Preset, then a TOML file, then the `{"section.key": value}` overrides, in that order."""
    if preset not in PRESET_VALUES:
        raise ConfigError(f"unknown preset '{preset}'; valid: {', '.join(PRESETS)}")
    cfg = Config(preset=preset)
    for key, value in PRESET_VALUES[preset].items():
        set_value(cfg, key, value)
    if toml_path:
        apply_dict(cfg, _moved_to_their_sections(load_toml(toml_path)))   # a config.toml of an older run loads
    if overrides is not None and not isinstance(overrides, Mapping):
        raise TypeError("build_config(overrides=...) takes a {'section.key': value} mapping; parse --set strings "
                        "with rctad.config.parse_sets")
    for key, value in (overrides or {}).items():
        set_value(cfg, key, value)
    validate(cfg)
    return cfg


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"config '{path}' is a folder; pass a .toml file (e.g. a run's config.toml)")
    if not path.is_file():
        raise ConfigError(f"config file '{path}' does not exist")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"config file '{path}' is not UTF-8 text; pass a TOML file") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"config file '{path}' is not valid TOML: {err}") from None


def apply_dict(cfg: Config, data: dict[str, Any]) -> None:
    """Apply a nested mapping as written by `to_toml` (sections of keys)."""
    for section_name, values in data.items():
        if section_name == "preset":
            if values != cfg.preset:
                raise ConfigError(f"config file is for preset '{values}', not '{cfg.preset}'; pass --preset {values}")
            continue
        if not isinstance(values, dict):
            raise ConfigError(f"config entry '{section_name}' must be a [section] table")
        for name, value in values.items():
            set_value(cfg, f"{section_name}.{name}", value)


def parse_sets(items: Iterable[str] | None) -> dict[str, str]:
    """`--set section.key=value` strings (the command-line edge) -> {key: value string}; a later
    repeat of a key wins. The values are typed by `set_value` against the current ones."""
    pairs: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise ConfigError(f"override '{item}' must look like key=value (e.g. rca.tau=0.75)")
        key, value = item.split("=", 1)
        pairs.pop(key.strip(), None)
        pairs[key.strip()] = value.strip()
    return pairs


_CHOICES: dict[str, tuple[str, ...]] = {
    "rca.conf_cue": ("decisive", "mean"),
    "rca.attention_input": ("accepted", "raw"),
    "rca.fallback_reliability": ("source", "frame", "skip"),
}


EGO_STATUS = ("history", "velocity", "none")     # planner.ego_status (rctad/model/planner/planner.py)


def check_tau(tau: float, what: str = "rca.tau") -> None:
    """RCA's reliability threshold lies in [0, 1]: the config's `rca.tau`, or a value of `rctad ablate --tau`."""
    if not 0.0 <= tau <= 1.0:
        raise ConfigError(f"{what} must lie in [0, 1], got {tau}")


def validate(cfg: Config) -> None:
    """Values that would fail later, reported now with the fix."""
    weights = cfg.loss.seg_pos_weight
    if len(weights) != len(SEG_CLASSES) or not all(math.isfinite(w) and w > 0 for w in weights):
        raise ConfigError(f"loss.seg_pos_weight must be {len(SEG_CLASSES)} positive weights, one per class of "
                          f"{', '.join(SEG_CLASSES)} (got {cfg.loss.seg_pos_weight})")
    total = sum(cfg.rca.alphas)
    if len(cfg.rca.alphas) != 5 or abs(total - 1.0) > 1e-6:
        raise ConfigError(f"rca.alphas must be five weights summing to 1 (got {cfg.rca.alphas}, sum {total:.4f})")
    check_tau(cfg.rca.tau)
    if cfg.planner.ego_status not in EGO_STATUS:
        raise ConfigError(f"planner.ego_status must be one of {', '.join(EGO_STATUS)}, got {cfg.planner.ego_status!r}")
    if cfg.planner.ego_status == "none" and cfg.planner.cv_prior:
        raise ConfigError("planner.ego_status=none reads no ego status, but planner.cv_prior=true extrapolates the "
                          "past ego positions; set planner.cv_prior=false with it")
    if cfg.model.backbone_depth not in (18, 34, 50, 101):
        raise ConfigError(f"model.backbone_depth must be 18, 34, 50 or 101, got {cfg.model.backbone_depth}")
    if cfg.model.feature_stride not in (4, 8):
        raise ConfigError(f"model.feature_stride must be 4 or 8, got {cfg.model.feature_stride}")
    for key in ("image_hw", "bev_hw"):
        hw = getattr(cfg.data, key)
        if len(hw) != 2 or min(hw) < 1:
            raise ConfigError(f"data.{key} must be H,W: two positive integers (e.g. 100,100), got "
                              f"{','.join(str(v) for v in hw)}")
    if not (math.isfinite(cfg.train.frozen_encoder_cache_gib) and cfg.train.frozen_encoder_cache_gib >= 0):
        raise ConfigError(f"train.frozen_encoder_cache_gib must be a finite number >= 0, got {cfg.train.frozen_encoder_cache_gib}")
    radii = cfg.decode.det_nms_radii
    if len(radii) not in (0, 1, len(DETECTION_CLASSES)) or any(r < 0 for r in radii):
        raise ConfigError(f"decode.det_nms_radii takes 1 or {len(DETECTION_CLASSES)} radii >= 0 (metres, "
                          f"{','.join(DETECTION_CLASSES)}), got {','.join(map(str, radii))}")
    cuts = cfg.decode.seg_thresholds
    if len(cuts) not in (0, 1, len(SEG_CLASSES)) or not all(0.0 < t < 1.0 for t in cuts):
        raise ConfigError(f"decode.seg_thresholds takes 1 or {len(SEG_CLASSES)} values in (0, 1) ({','.join(SEG_CLASSES)}), "
                          f"got {','.join(map(str, cuts))}")
    for key in ("bn_frames", "calibration_frames"):
        if getattr(cfg.train, key) < 1:
            raise ConfigError(f"train.{key} must be >= 1 (the training key frames the pass after a stage plays), "
                              f"got {getattr(cfg.train, key)}")
    if not (0.0 < cfg.train.cue_reference_quantile <= 0.5):
        raise ConfigError("train.cue_reference_quantile must lie in (0, 0.5] (0.5: the median), got "
                          f"{cfg.train.cue_reference_quantile}")
    if not 0.0 <= cfg.train.lr_floor <= 1.0:
        raise ConfigError(f"train.lr_floor must lie in [0, 1] (a fraction of train.lr), got {cfg.train.lr_floor}")
    for key in ("lr", "backbone_lr_mult", "stage2_perception_lr_mult"):
        value = getattr(cfg.train, key)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"train.{key} must be a finite number >= 0, got {value}")
    for key, allowed in _CHOICES.items():
        section, name = key.split(".")
        value = getattr(getattr(cfg, section), name)
        if value not in allowed:
            raise ConfigError(f"{key} must be one of {', '.join(allowed)}, got '{value}'")
    for key in ("global_batch", "stage1_epochs", "stage2_epochs"):
        if getattr(cfg.train, key) < 0:
            raise ConfigError(f"train.{key} must be >= 0 (0: off), got {getattr(cfg.train, key)}")
    if cfg.train.stage not in (0, 1, 2):
        raise ConfigError(f"train.stage must be 0 (both), 1 or 2, got {cfg.train.stage}")


def to_toml(cfg: Config) -> str:
    """Serialise to TOML (sections of scalars and arrays); `load_toml` + `apply_dict` reverse it."""
    lines = [f'preset = "{cfg.preset}"']
    for f in fields(cfg):
        section = getattr(cfg, f.name)
        if not dataclasses.is_dataclass(section):
            continue
        lines.append(f"\n[{f.name}]")
        for sf in fields(section):
            lines.append(f"{sf.name} = {_toml_value(getattr(section, sf.name))}")
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


# Keys added after checkpoints were already written, whose default changed what a model computes
# without changing its parameters: a stored config that lacks one was trained with this value.
_STORED_BEFORE_KEY: dict[str, Any] = {
    "planner.gnn_residual": False,   # checkpoints before the Eq. 10 residual ran Z = GNN(H)
}


def config_from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a Config from `Config.to_dict()` output (as stored in checkpoints); a key missing from
    the stored dict takes the value the code had before the key existed (`_STORED_BEFORE_KEY`)."""
    cfg = Config(preset=data.get("preset", "tiny"))
    for key, value in _STORED_BEFORE_KEY.items():
        section, name = key.split(".")
        if name not in data.get(section, {}):
            set_value(cfg, key, value)
    apply_dict(cfg, {k: v for k, v in _moved_to_their_sections(data).items() if k != "preset"})
    validate(cfg)
    return cfg


def _moved_to_their_sections(data: dict[str, Any]) -> dict[str, Any]:
    """A stored config with the keys of MOVED_KEYS under their new sections (checkpoints written before)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for old, new in MOVED_KEYS.items():
        (old_section, old_name), (new_section, new_name) = old.split("."), new.split(".")
        if old_name in out.get(old_section, {}):
            value = out[old_section].pop(old_name)
            out.setdefault(new_section, {}).setdefault(new_name, value)
    return out

