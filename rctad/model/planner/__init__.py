"""Temporal Trajectory Planner (Section III-C, Eq. 9-12)."""
from rctad.model.planner.gnn import GraphAttention, InteractionGNN
from rctad.model.planner.heads import TrajectoryHeads
from rctad.model.planner.planner import PlannerSlot, TemporalTrajectoryPlanner
from rctad.model.planner.temporal import Sequence, TemporalEncoder

__all__ = ["TemporalTrajectoryPlanner", "PlannerSlot", "TemporalEncoder", "Sequence", "GraphAttention",
           "InteractionGNN", "TrajectoryHeads"]
