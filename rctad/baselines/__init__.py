"""Planner baselines that use no images: they show how much of a planning number is ego status."""
