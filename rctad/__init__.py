"""RCT-AD: Reliable Context-Aware and Temporal planning for camera-only autonomous driving.

Subpackages: `rctad.data` (nuScenes records and frame streams), `rctad.synth` (a nuScenes-format
synthetic set), `rctad.model` (backbone, BEV encoder, RCA, heads, planner), `rctad.train`,
`rctad.evaluation`, plus `rctad.corruptions`, `rctad.reports` and `rctad.cli` (installed from the
top-level folders of the same names).
"""
__version__ = "0.1.0"
