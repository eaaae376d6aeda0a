"""Moved to `rctad.runtime.distributed` (shared by training and evaluation); this alias keeps imports of the
old path working while other branches merge."""
from rctad.runtime.distributed import *  # noqa: F401,F403
