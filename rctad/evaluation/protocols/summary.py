"""Console lines for metrics.json's "protocols" block: the named protocols side by side."""
from __future__ import annotations


def _f(v, digits: int = 3) -> str:
    return "-" if v is None else f"{float(v):.{digits}f}"


def format_protocols(m: dict) -> list[str]:
    block = m.get("protocols") or {}
    plans, motions = block.get("planning") or {}, block.get("motion") or {}
    lines = []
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
    missing = {k: v for k, v in ((m.get("inputs") or {}).get("missing_samples") or {}).items() if v}
    if missing:
        lines.append("scored with samples missing (--allow-missing): "
                     + ", ".join(f"{k} {v}" for k, v in missing.items()))
    return lines
