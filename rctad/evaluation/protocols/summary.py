"""Console lines for metrics.json's "protocols" block: the named protocols side by side."""
from __future__ import annotations


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v):.{digits}f}"


def format_protocols(m: dict) -> list[str]:
    block = m.get("protocols") or {}
    plans, motions = block.get("planning") or {}, block.get("motion") or {}
    pdm, kerb = plans.get("pdm-open"), plans.get("bev-planner-curb")
    plans = {k: v for k, v in plans.items() if k not in ("pdm-open", "bev-planner-curb")}
    lines = format_pdm(pdm) if pdm else []
    if kerb:
        rates = kerb.get("curb_collision") or {}
        lines.append("curb collision (BEV-Planner) %  " + "  ".join(f"{h} {_f(rates.get(h), 2)}" for h in ("1s", "2s", "3s", "avg")))
    if plans:
        lines.append(f"{'planning by protocol':<22}" + "".join(f"{n:>28}" for n in plans))
        for metric, unit, digits in (("L2", "m", 3), ("collision", "%", 2)):
            for h in ("1s", "2s", "3s", "avg"):
                lines.append(f"  {metric + ' ' + h + ' (' + unit + ')':<20}"
                             + "".join(f"{_f((b.get(metric) or {}).get(h), digits):>28}" for b in plans.values()))
        lines.append(f"  {'samples scored':<20}" + "".join(f"{b.get('num_samples', '-'):>28}" for b in plans.values()))
    for name, b in motions.items():
        for g in ("car", "pedestrian"):
            r = b.get(g) or {}
            lines.append(f"motion [{name}] {g:<10} minADE {_f(r.get('minADE'))}  minFDE {_f(r.get('minFDE'))}  "
                         f"MR {_f(r.get('MR'))}  EPA {_f(r.get('EPA'))}")
    lines += format_dependence(m.get("perception_dependence"))
    missing = {k: v for k, v in ((m.get("inputs") or {}).get("missing_samples") or {}).items() if v}
    if missing:
        lines.append("scored with samples missing (--allow-missing): "
                     + ", ".join(f"{k} {v}" for k, v in missing.items()))
    return lines


PDM_KEYS = ("NC", "DAC", "TTC", "EP", "C", "PDMS")


def format_pdm(b: dict) -> list[str]:
    """pdm-open: the plan's, constant velocity's and the GT plan's means side by side."""
    lines = [f"{'pdm-open (NAVSIM PDM)':<22}" + "".join(f"{k:>8}" for k in PDM_KEYS)]
    for label, row in (("plan", b), ("constant velocity", b.get("baseline_cv") or {}), ("GT plan", b.get("gt_plan") or {})):
        lines.append(f"  {label:<20}" + "".join(f"{_f(row.get(k)):>8}" for k in PDM_KEYS))
    lines.append(f"  {'frames scored':<20}{b.get('num_samples', '-'):>8}")
    return lines


def format_dependence(block: dict | None) -> list[str]:
    """perception_dependence: each probe's scores and how far its plans moved from the clean ones."""
    if not block:
        return []
    lines = [f"{'perception dependence':<22}{'L2 avg':>8}{'NC':>8}{'DAC':>8}{'PDMS':>8}{'moved m':>9}{'max m':>8}"]
    for name in ("clean", "blind_cameras", "no_ego_status"):
        r = block.get(name) or {}
        d = r.get("displacement") or {}
        lines.append(f"  {name:<20}" + "".join(f"{_f(r.get(k)):>8}" for k in ("L2_avg", "NC", "DAC", "PDMS"))
                     + f"{_f(d.get('mean_m'), 2):>9}{_f(d.get('max_m'), 2):>8}")
    return lines
