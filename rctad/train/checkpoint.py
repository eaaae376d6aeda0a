"""Moved to `rctad.runtime.checkpoint` (shared by training and evaluation); this alias keeps imports of the
old path working while other branches merge."""
from rctad.runtime.checkpoint import *  # noqa: F401,F403
