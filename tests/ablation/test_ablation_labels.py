"""Every ablation variant of Tables VI-IX differs from the default run in exactly the switches its table's
label columns name (the report prints those columns from the run's config: reports/tables.py), and the
label it prints is what the run did."""
from __future__ import annotations

import dataclasses

import pytest

from rctad.ablation.variants import (alpha_sweep, component_variants, no_filo, no_rca, rca_filo_variants,
                                     tau_sweep)
from rctad.config import build_config

LABEL_KEYS = {                      # the columns each table labels its rows with
    "VI": {"rca.enabled", "planner.enabled", "model.det_seg_head"},
    "VII": {"rca.enabled", "rca.filo"},
    "VIII": {"rca.tau"},
    "IX": {"rca.alphas"},
}
VARIANTS = [*component_variants(), *rca_filo_variants(), no_filo(), no_rca(), *tau_sweep([0.65, 0.75, 0.85]),
            *alpha_sweep()]


def flat(cfg) -> dict:
    return {f"{s.name}.{f.name}": getattr(getattr(cfg, s.name), f.name)
            for s in dataclasses.fields(cfg) if dataclasses.is_dataclass(getattr(cfg, s.name))
            for f in dataclasses.fields(getattr(cfg, s.name))}


def label(cfg, table: str) -> dict:
    """What the report's columns say of a run with this config (FILO lives inside RCA: reports/runs.py)."""
    values = {k: flat(cfg)[k] for k in LABEL_KEYS[table]}
    if "rca.filo" in values:
        values["rca.filo"] = values["rca.filo"] and cfg.rca.enabled
    return values


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: f"{v.table}-{v.name}")
def test_variant_differs_from_default_only_in_its_label_switches(variant):
    default = build_config("tiny")
    run = default.with_overrides(variant.overrides)
    changed = {k for k, v in flat(run).items() if flat(default)[k] != v}
    assert changed <= LABEL_KEYS[variant.table], f"{variant.name} also changes {changed - LABEL_KEYS[variant.table]}"
    assert set(variant.overrides) <= LABEL_KEYS[variant.table]
    shown = label(run, variant.table)
    for key in changed:
        assert shown[key] == flat(run)[key]          # the changed switch is printed as it ran


def test_no_variant_claims_filo_without_rca():
    for v in VARIANTS:
        run = build_config("tiny").with_overrides(v.overrides)
        if not run.rca.enabled:
            assert "FILO on" not in v.description and label(run, "VII").get("rca.filo", False) is False


def test_table_vi_descriptions_match_the_switches():
    for v in component_variants():
        run = build_config("tiny").with_overrides(v.overrides)
        assert f"planner {'on' if run.planner.enabled else 'off'}" in v.description
        assert f"Det&Seg head {'on' if run.model.det_seg_head else 'off'}" in v.description and run.rca.enabled
