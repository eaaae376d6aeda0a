"""Reliable Context Awareness (Section III-B, Eq. 2-8, Algorithm 1)."""
from rctad.model.rca.bank import MemoryBank, ReliabilityGate, instance_update
from rctad.model.rca.filo import FiloBuffer, decay_weight
from rctad.model.rca.fusion import ChannelAttention, fusion_weights, reliability_fusion
from rctad.model.rca.module import RCA, FrameContext, RcaSlot
from rctad.model.rca.score import blend_weight, reliability_score
from rctad.model.rca.warp import delta_pose_between, warp_bev

__all__ = ["RCA", "RcaSlot", "FrameContext", "reliability_score", "blend_weight", "warp_bev",
           "delta_pose_between", "FiloBuffer", "decay_weight", "MemoryBank", "ReliabilityGate",
           "instance_update", "ChannelAttention", "reliability_fusion", "fusion_weights"]
