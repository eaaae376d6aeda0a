"""Frozen parameter objects of the model's modules, and `model_params(cfg)`: the one place that reads them
off a Config (DETR's `build(args)` pattern). A module takes its own params object (or plain scalars) and
never sees the Config, so editing a training setting cannot change what the model computes, and nothing
writes into a config after the model is built.

    p = model_params(cfg)          # ModelParams: encoder, det, map, planner, rca, track, loss, flags
    RCTAD(p)                       # what `rctad.model.build(cfg)` does
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from rctad.config import Config
from rctad.geometry import BevGrid


@dataclass(frozen=True)
class EncoderParams:
    """BevEncoder (Eq. 1): backbone, FPN and the deformable BEV layers."""

    grid: BevGrid
    embed: int
    heads: int
    backbone_depth: int
    pretrained: str
    norm_eval: bool
    feature_stride: int
    fpn_levels: int
    bev_heights: tuple[float, ...]
    layers: int
    points: int
    activation_checkpointing: bool = False


@dataclass(frozen=True)
class DetSegParams:
    """DetSegHead (Eq. 13-14)."""

    grid: BevGrid
    embed: int
    heads: int
    num_queries: int
    decoder_layers: int
    points: int


@dataclass(frozen=True)
class MapParams:
    """MapHead: learned map queries over the BEV; polylines of `points` points in +-`range_xy` metres."""

    grid: BevGrid
    embed: int
    heads: int
    num_queries: int
    decoder_layers: int
    points: int
    range_xy: tuple[float, float]


@dataclass(frozen=True)
class PlannerParams:
    """TemporalTrajectoryPlanner (Eq. 9-11); the switches are those of `[planner]`."""

    embed: int
    heads: int
    bev_range: float
    motion_modes: int
    plan_modes: int
    motion_history: int
    plan_history: int
    motion_steps: int
    plan_steps: int
    enabled: bool
    temporal_lstm: bool
    gnn_layers: int
    gnn_residual: bool
    cv_prior: bool
    num_motion_states: int
    ego_status: str = "history"
    agent_set: bool = False


@dataclass(frozen=True)
class RCAParams:
    """RCA (Algorithm 1): the `[rca]` settings but `enabled` (which decides whether RCA is built), and the
    detection-peak count and threshold of the stability cue (`model.num_queries`, `model.track_new_threshold`)."""

    filo: bool
    tau: float
    alphas: tuple[float, float, float, float, float]
    max_iters: int
    capacity: int
    bank_size: int
    decay_beta: float
    topk_conf: int
    straight_through: bool
    route_in_stage1: bool
    conf_cue: str
    calibrate_cues: bool
    attention_input: str
    fallback_reliability: str
    maintain_reliable_frames: bool
    num_queries: int
    track_new_threshold: float


@dataclass(frozen=True)
class TrackParams:
    """InstanceMemory (tracking by query propagation)."""

    max_instances: int
    score_decay: float
    new_threshold: float
    embed: int


@dataclass(frozen=True)
class LossWeights:
    """The `[loss]` weights of Eq. 12, 14 and 15 (field names as in LossConfig)."""

    det: float
    det_heatmap: float
    det_2d: float
    seg: float
    seg_pos_weight: tuple[float, ...]
    map: float
    motion: float
    plan: float
    mem: float
    plan_cls: float
    plan_reg: float
    plan_stat: float


@dataclass(frozen=True)
class LossParams:
    """What the loss functions need: the BEV grid, the vector-map extent, the weights, Psi_stat classes."""

    grid: BevGrid
    map_range_xy: tuple[float, float]
    weights: LossWeights
    num_motion_states: int

    @property
    def cell_size(self) -> tuple[float, float]:
        """Metres per BEV cell along x (rows) and y (columns)."""
        hb, wb = self.grid.hw
        return 2 * self.grid.range / hb, 2 * self.grid.range / wb


@dataclass(frozen=True)
class ModelParams:
    """Everything RCTAD is built from."""

    grid: BevGrid
    embed: int
    encoder: EncoderParams
    det: DetSegParams
    map: MapParams
    planner: PlannerParams
    rca: RCAParams
    track: TrackParams
    loss: LossParams
    rca_enabled: bool
    det_seg_head: bool


def _copy(section, cls):
    """A frozen `cls` from the same-named fields of a config section (tuples stay tuples)."""
    return cls(**{f.name: _frozen(getattr(section, f.name)) for f in fields(cls)})


def _frozen(value):
    return tuple(value) if isinstance(value, list) else value


def grid_of(cfg: Config) -> BevGrid:
    """The one BEV grid of a config (`data.bev_range`, `data.bev_hw`)."""
    return BevGrid(cfg.data.bev_range, tuple(cfg.data.bev_hw))


def rca_params(cfg: Config) -> RCAParams:
    own = {f.name: _frozen(getattr(cfg.rca, f.name)) for f in fields(cfg.rca) if f.name != "enabled"}
    return RCAParams(**own, num_queries=cfg.model.num_queries, track_new_threshold=cfg.model.track_new_threshold)


def track_params(cfg: Config) -> TrackParams:
    m = cfg.model
    return TrackParams(m.max_instances, m.track_score_decay, m.track_new_threshold, m.embed)


def loss_params(cfg: Config) -> LossParams:
    return LossParams(grid_of(cfg), tuple(cfg.data.map_range_xy), _copy(cfg.loss, LossWeights),
                      cfg.planner.num_motion_states)


def planner_params(cfg: Config) -> PlannerParams:
    m, d, p = cfg.model, cfg.data, cfg.planner
    return PlannerParams(embed=m.embed, heads=m.heads, bev_range=d.bev_range, motion_modes=m.motion_modes,
                         plan_modes=m.plan_modes, motion_history=d.motion_history, plan_history=d.plan_history,
                         motion_steps=d.motion_steps, plan_steps=d.plan_steps, enabled=p.enabled,
                         temporal_lstm=p.temporal_lstm, gnn_layers=p.gnn_layers, gnn_residual=p.gnn_residual,
                         cv_prior=p.cv_prior, num_motion_states=p.num_motion_states, ego_status=p.ego_status,
                         agent_set=p.agent_set)


def encoder_params(cfg: Config) -> EncoderParams:
    m = cfg.model
    return EncoderParams(grid=grid_of(cfg), embed=m.embed, heads=m.heads, backbone_depth=m.backbone_depth,
                         pretrained=m.pretrained, norm_eval=bool(m.norm_eval), feature_stride=m.feature_stride,
                         fpn_levels=m.fpn_levels, bev_heights=tuple(m.bev_heights), layers=m.encoder_layers,
                         points=m.encoder_points, activation_checkpointing=bool(m.activation_checkpointing))


def det_params(cfg: Config) -> DetSegParams:
    m = cfg.model
    return DetSegParams(grid_of(cfg), m.embed, m.heads, m.num_queries, m.decoder_layers, m.encoder_points)


def map_params(cfg: Config) -> MapParams:
    m = cfg.model
    return MapParams(grid_of(cfg), m.embed, m.heads, m.num_map_queries, m.decoder_layers, cfg.data.map_points,
                     tuple(cfg.data.map_range_xy))


def model_params(cfg: Config) -> ModelParams:
    """Read every model setting off `cfg` once."""
    return ModelParams(grid=grid_of(cfg), embed=cfg.model.embed, encoder=encoder_params(cfg), det=det_params(cfg),
                       map=map_params(cfg), planner=planner_params(cfg), rca=rca_params(cfg),
                       track=track_params(cfg), loss=loss_params(cfg), rca_enabled=cfg.rca.enabled,
                       det_seg_head=cfg.model.det_seg_head)

