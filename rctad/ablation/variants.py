"""The paper's ablations (Tables VI-IX) as config variants.

Inference-time switches (Tables VII-IX: RCA on/off, FILO on/off, tau, alphas) run on one trained
checkpoint. Table VI's components (RCA, Temporal Trajectory Planner, Detection and Segmentation Head)
change what is learned, so a faithful Table VI retrains each variant (`retrain=True`); evaluated on
one checkpoint instead, they are labelled "inference-time removal" in the summary.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from rctad.config import RCAConfig, check_tau
from rctad.errors import UserError

DEFAULT_ALPHAS = RCAConfig().alphas   # the paper's Eq. 6 weights, defined once in rctad.config
ALPHA_NAMES = ("IoU", "Conf", "1-H", "S", "P")


@dataclass(frozen=True)
class Variant:
    name: str
    table: str                       # "VI", "VII", "VIII", "IX"
    overrides: dict = field(default_factory=dict)
    learned: bool = False            # True: changes what is trained (needs --retrain to be faithful)
    description: str = ""


def rca_filo_variants() -> list[Variant]:
    """Table VII: RCA off, RCA without FILO, both on. The paper's "RCA off, FILO on" row has no variant:
    FILO (Eq. 5) holds the frames RCA's routing accepted, so `rca.enabled=False` removes FILO as well
    (the report's Table VII says so under the table)."""
    return [
        Variant("no_rca", "VII", {"rca.enabled": False}, description="RCA off (FILO with it)"),
        Variant("rca_no_filo", "VII", {"rca.enabled": True, "rca.filo": False}, description="RCA on, FILO off"),
        Variant("rca_filo", "VII", {"rca.enabled": True, "rca.filo": True}, description="RCA on, FILO on (default)"),
    ]


def no_filo() -> Variant:
    return Variant("no_filo", "VII", {"rca.filo": False}, description="FILO short-term buffer off")


def no_rca() -> Variant:
    return Variant("no_rca", "VII", {"rca.enabled": False}, description="RCA off: the BEV feature passes unchanged")


def tau_sweep(taus: list[float]) -> list[Variant]:
    """Table VIII: the reliability threshold tau."""
    out = []
    for tau in taus:
        check_tau(tau, "--tau values")
        out.append(Variant(f"tau_{tau:.2f}", "VIII", {"rca.tau": tau}, description=f"tau = {tau:.2f}"))
    return out


def perturb_alphas(alphas: tuple[float, ...], index: int, delta: float) -> tuple[float, ...]:
    """Table IX protocol: move alpha_index by delta, rescale the other four proportionally so the
    five still sum to 1. (The paper's printed rows leave the others unchanged, so they do not sum
    to 1; the simplex constraint of Eq. 2 is what we keep.)"""
    moved = alphas[index] + delta
    if not 0.0 < moved < 1.0:
        raise UserError(f"alpha_{index + 1} = {alphas[index]} moved by {delta:+.2f} leaves (0, 1)")
    rest_old = 1.0 - alphas[index]
    scale = (1.0 - moved) / rest_old
    out = [a * scale for a in alphas]
    out[index] = moved
    return tuple(round(a, 6) for a in out)


def alpha_sweep(alphas: tuple[float, ...] = DEFAULT_ALPHAS, delta: float = 0.10) -> list[Variant]:
    """Table IX: -alpha_1, +alpha_1, -alpha_2, +alpha_2 around `alphas` (a checkpoint's, by default the
    paper's), and those weights themselves; a move that would leave (0, 1) is left out."""
    out = []
    for index in (0, 1):
        for sign, tag in ((-1, "minus"), (1, "plus")):
            if not 0.0 < alphas[index] + sign * delta < 1.0 or alphas[index] >= 1.0:
                continue
            new = perturb_alphas(alphas, index, sign * delta)
            out.append(Variant(f"alpha{index + 1}_{tag}", "IX", {"rca.alphas": new},
                               description=f"{'-' if sign < 0 else '+'}alpha_{index + 1} ({ALPHA_NAMES[index]})"))
    what = "selected (default)" if tuple(alphas) == tuple(DEFAULT_ALPHAS) else "the checkpoint's (fitted on training frames)"
    out.append(Variant("alpha_default", "IX", {"rca.alphas": tuple(alphas)}, description=what))
    return out


def component_variants() -> list[Variant]:
    """Table VI: the four rows (RCA always on; planner and Det&Seg head toggled)."""
    rows = [
        ("rca_only", False, False),
        ("rca_head", False, True),
        ("rca_planner", True, False),
        ("full", True, True),
    ]
    return [
        Variant(name, "VI", {"rca.enabled": True, "planner.enabled": planner, "model.det_seg_head": head},
                learned=True, description=f"RCA, planner {'on' if planner else 'off'}, Det&Seg head {'on' if head else 'off'}")
        for name, planner, head in rows
    ]


def parse_floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UserError(f"{what} must be comma-separated numbers like 0.65,0.75,0.85, got '{text}'") from None
