"""What training and evaluation both run on: checkpoint files (`checkpoint.py`) and the process /
device set-up, single or under torchrun (`distributed.py`). The lowest package that needs them, so
that `rctad.evaluation` imports nothing from `rctad.train`."""
