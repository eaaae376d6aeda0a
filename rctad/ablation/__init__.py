"""The paper's ablations (Tables VI-IX), all in one package:

  variants.py  each ablation as a config variant (`Variant`, `no_filo`, `tau_sweep`, ...);
  request.py   from `rctad ablate` flags to variants, a corruption schedule and a retraining function;
  run.py       every variant evaluated (or retrained first) into its own run directory + ablation.json.

The CLI (`cli/ablate.py`) only parses its flags and prints `run.format_summary`.
"""
from rctad.ablation.variants import (DEFAULT_ALPHAS, Variant, alpha_sweep, component_variants, no_filo, no_rca,
                                     parse_floats, perturb_alphas, rca_filo_variants, tau_sweep)

__all__ = ["DEFAULT_ALPHAS", "Variant", "alpha_sweep", "component_variants", "no_filo", "no_rca", "parse_floats",
           "perturb_alphas", "rca_filo_variants", "tau_sweep"]
