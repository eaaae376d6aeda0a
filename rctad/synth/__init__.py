"""Synthetic nuScenes-format datasets that the unmodified nuscenes-devkit reads and scores.

`write_dataset(out_dir, ...)` builds a road world per map location (world.py), simulates the ego
and agents of all 10 detection classes (agents.py, motion.py), adds objects of the 13 other nuScenes
categories (others.py), renders six cameras (render.py) and a lidar (lidar.py), and writes the 13
tables (tables.py) and the map expansion (maps.py).
"""
from rctad.synth.writer import read_summary, scene_plan, write_dataset

__all__ = ["write_dataset", "read_summary", "scene_plan"]
