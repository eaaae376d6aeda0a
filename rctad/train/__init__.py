"""Two-stage training of RCT-AD: the loop (`loop.py`), optimisation, checkpoints, distributed set-up."""
