"""Seeded OpenCV corruptions for six-camera streams."""
