"""Run directories -> tables mirroring the paper's Tables I-X, markdown and figures."""
