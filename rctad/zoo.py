"""Shipped models: trained weights that come with the package, named, carded and verified by hash.

A shipped model NAME is three files in `rctad/weights/`:
- `NAME.pt`: an rctad checkpoint (`rctad.runtime.checkpoint` format) holding fp16 weights and the
  training config, nothing else (no optimiser, no stream state);
- `NAME.json`: its model card (`ModelCard`): the exact training command, code version and commit, the
  fingerprints of the training data and of the data its metrics were measured on, wall time, machine,
  the weights' sha256 and the metrics that `rctad eval` gives with these weights, clean and under the
  demo's corruption grid;
- `NAME.md`: the same card for people.

`resolve_checkpoint("NAME")` returns the weights' path after checking that the card is of this code
version and that the file's sha256 is the card's; anything else is refused with one line (exit 2).
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rctad import __version__
from rctad.errors import UserError

WEIGHTS_DIR = Path(__file__).parent / "weights"
WEIGHTS_DIR_ENV = "RCTAD_WEIGHTS_DIR"   # another folder of shipped models (a site-wide one, or a test's)
DEFAULT_TRAIN_CHECKPOINT = Path("runs") / "train" / "final.pt"   # where `rctad train` writes by default
DEFAULT_SHIPPED = "tiny-synth-2"
# Models that shipped once and were replaced: old name -> (its successor, why); refused by name with one line.
RETIRED: dict[str, tuple[str, str]] = {
    "tiny-synth": ("tiny-synth-2", "trained on the reacting world, issue 34; docs/shipped-model.md"),
}


@dataclass(frozen=True)
class ModelCard:
    """The card of one shipped model (NAME.json), as written by `benchmarks/ship_model.py`."""
    name: str
    weights: str                 # file name inside WEIGHTS_DIR
    sha256: str
    code_version: str            # rctad.__version__ the weights were carded with
    data: dict[str, Any]         # what it was trained on (dataroot, version, splits, fingerprint) and scored on
                                 # (eval_fingerprint: equal, or later data the card was measured again on)
    fields: dict[str, Any]       # everything else of the card (command, commit, wall, machine, metrics, probe)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ModelCard":
        core = {k: d[k] for k in ("name", "weights", "sha256", "code_version", "data")}
        return cls(**core, fields={k: v for k, v in d.items() if k not in core})

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "weights": self.weights, "sha256": self.sha256,
                "code_version": self.code_version, "data": self.data, **self.fields}


def shipped_dir(weights_dir: Path | None = None) -> Path:
    """`weights_dir`, else $RCTAD_WEIGHTS_DIR, else the package's rctad/weights; $RCTAD_WEIGHTS_DIR set
    to an empty value or to no folder is refused (it would silently hide every shipped model)."""
    if weights_dir:
        return Path(weights_dir)
    env = os.environ.get(WEIGHTS_DIR_ENV)
    if env is None:
        return WEIGHTS_DIR
    if not env.strip() or not Path(env).is_dir():
        raise UserError(f"${WEIGHTS_DIR_ENV} is '{env}', which is not a folder; point it at a folder of shipped "
                        f"models or unset it (the package's own are in {WEIGHTS_DIR})")
    return Path(env)


def shipped_names(weights_dir: Path | None = None) -> list[str]:
    """Names of the models whose card lies in `weights_dir`, sorted."""
    weights_dir = shipped_dir(weights_dir)
    return sorted(p.stem for p in weights_dir.glob("*.json")) if weights_dir.is_dir() else []


def read_card(name: str, weights_dir: Path | None = None) -> ModelCard:
    weights_dir = shipped_dir(weights_dir)
    path = weights_dir / f"{name}.json"
    if not path.is_file() and name in RETIRED:
        successor, why = RETIRED[name]
        raise UserError(f"shipped model '{name}' was replaced by '{successor}' ({why}); "
                        f"use --checkpoint {successor}, or check out an older rctad for '{name}'")
    if not path.is_file():
        known = ", ".join(shipped_names(weights_dir)) or "none"
        raise UserError(f"no shipped model named '{name}' (shipped: {known}; `rctad models` lists them); "
                        f"or pass the path of a final.pt written by `rctad train`")
    from rctad.schemas.card import read_card_json
    return ModelCard.from_dict(read_card_json(path))


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def verified_weights(name: str, weights_dir: Path | None = None) -> tuple[Path, ModelCard]:
    """The weights file of shipped model `name`, after the code-version and sha256 checks."""
    weights_dir = shipped_dir(weights_dir)
    card = read_card(name, weights_dir)
    if card.code_version != __version__:
        raise UserError(f"shipped model '{name}' was carded with rctad {card.code_version}, this is rctad "
                        f"{__version__}; re-card it (benchmarks/ship_model.py) or install rctad {card.code_version}")
    path = weights_dir / card.weights
    if not path.is_file():
        raise UserError(f"shipped model '{name}': weights file '{path}' is missing; reinstall the package")
    actual = sha256_file(path)
    if actual != card.sha256:
        raise UserError(f"shipped model '{name}': weights file '{path}' has sha256 {actual[:12]}..., its card "
                        f"says {card.sha256[:12]}...; the file is damaged or replaced, reinstall the package")
    return path, card


def is_model_name(spec: str) -> bool:
    """A spec without a path separator or a file suffix names a shipped model."""
    return "/" not in spec and "\\" not in spec and not Path(spec).suffix


@dataclass(frozen=True)
class ResolvedCheckpoint:
    path: Path
    card: ModelCard | None       # set for a shipped model
    why: str                     # one line for the user: which checkpoint and why


def resolve_checkpoint(spec: str | None, weights_dir: Path | None = None) -> ResolvedCheckpoint:
    """`--checkpoint` as typed: a shipped model's name, a path, or nothing (then `runs/train/final.pt`
    where `rctad train` has written it, else the default shipped model)."""
    weights_dir = shipped_dir(weights_dir)
    if spec is not None and not str(spec).strip():
        raise UserError("--checkpoint is empty; pass a final.pt written by `rctad train` or a shipped model's name "
                        "(`rctad models`), or leave the option out for the default")
    if spec:
        if is_model_name(spec) and not Path(spec).exists():
            path, card = verified_weights(spec, weights_dir)
            return ResolvedCheckpoint(path, card, f"checkpoint: shipped model '{spec}' (sha256 verified)" + _applies(card))
        return ResolvedCheckpoint(Path(spec), None, f"checkpoint: {spec}")
    if DEFAULT_TRAIN_CHECKPOINT.is_file():
        return ResolvedCheckpoint(DEFAULT_TRAIN_CHECKPOINT, None,
                                  f"checkpoint: {DEFAULT_TRAIN_CHECKPOINT} (no --checkpoint given; written by `rctad train`)")
    if DEFAULT_SHIPPED in shipped_names(weights_dir):
        path, card = verified_weights(DEFAULT_SHIPPED, weights_dir)
        return ResolvedCheckpoint(path, card, f"checkpoint: shipped model '{DEFAULT_SHIPPED}' (no --checkpoint given "
                                              f"and no {DEFAULT_TRAIN_CHECKPOINT}; sha256 verified)" + _applies(card))
    raise UserError(f"--checkpoint is required: pass a final.pt written by `rctad train` or a shipped model's name "
                    f"(none found at {DEFAULT_TRAIN_CHECKPOINT})")


def format_inference(keys: dict[str, Any]) -> str:
    """A card's `inference` keys as `--set` would spell them: "decode.det_nms_radii=4,8,..."."""
    return ", ".join(f"{k}={','.join(f'{x:g}' for x in v) if isinstance(v, list) else v}" for k, v in keys.items())


def _applies(card: ModelCard) -> str:
    """What the card sets at inference, as the log line's tail ('' when nothing)."""
    shown = format_inference(card.fields.get("inference") or {})
    return f"; its card sets {shown} (a --set wins)" if shown else ""


def describe_shipped(weights_dir: Path | None = None) -> str:
    """One block per shipped model: name, file, size, hash, training and clean val metrics."""
    weights_dir = shipped_dir(weights_dir)
    names = shipped_names(weights_dir)
    if not names:
        return "no shipped models in this installation"
    lines = []
    for name in names:
        card = read_card(name, weights_dir)
        f = card.fields
        clean = (f.get("metrics") or {}).get("clean") or {}
        heads = ", ".join(f"{k} {clean[k]:.3f}" for k in ("mAP", "NDS", "mIoU", "L2_avg") if clean.get(k) is not None)
        lines += [f"{name}  ({card.weights}, {f.get('bytes', 0) / 2**20:.1f} MiB, sha256 {card.sha256[:12]}..., "
                  f"rctad {card.code_version})",
                  f"  trained: {f.get('command', '?')}",
                  f"  clean {card.data.get('val_split', 'val')}: {heads or '-'}",
                  f"  card: {weights_dir / (name + '.md')}"]
    return "\n".join(lines)


def card_for_weights(path: Path, weights_dir: Path | None = None) -> ModelCard | None:
    """The card of a shipped weights file (a path inside `weights_dir` named by a card), else None."""
    weights_dir = shipped_dir(weights_dir)
    path = Path(path).resolve()
    for name in shipped_names(weights_dir):
        card = read_card(name, weights_dir)
        if (weights_dir / card.weights).resolve() == path:
            return card
    return None


def inference_settings(checkpoint: Path, weights_dir: Path | None = None) -> dict[str, Any]:
    """The config keys a shipped model's card sets at inference (`inference`, e.g. the circle-NMS radii
    calibrated on its training split by benchmarks/calibrate_nms.py); {} for any other checkpoint. An
    evaluation's own overrides win over them."""
    card = card_for_weights(checkpoint, weights_dir)
    return dict(card.fields.get("inference", {})) if card else {}


_FINGERPRINTS: dict[tuple[str, str], str] = {}
_WARNED: set[tuple[str, str, str]] = set()   # (dataroot, version, card sha): warned once per process


def data_warning(checkpoint: Path, dataroot: Path, version: str, weights_dir: Path | None = None) -> str | None:
    """A warning line when a shipped model is scored on a dataroot of its card's version whose
    fingerprint differs from the one its card's metrics were measured on (`data.eval_fingerprint`, else
    the training data's `data.fingerprint`): its metrics are then not the card's; None otherwise, and None
    after the first warning for the same dataroot and card in this process (one warning per command)."""
    weights_dir = shipped_dir(weights_dir)
    from rctad.data.fingerprint import dataroot_fingerprint

    card = card_for_weights(checkpoint, weights_dir)
    recorded = (card.data.get("eval_fingerprint") or card.data.get("fingerprint") or {}) if card else {}
    if not recorded.get("sha256") or version != card.data.get("version"):
        return None
    key = (str(Path(dataroot).resolve()), version)
    if key not in _FINGERPRINTS:
        _FINGERPRINTS[key] = dataroot_fingerprint(dataroot, version, recorded.get("scope", "all"))["sha256"]
    if _FINGERPRINTS[key] == recorded["sha256"] or (*key, recorded["sha256"]) in _WARNED:
        return None
    _WARNED.add((*key, recorded["sha256"]))
    return (f"warning: dataroot '{dataroot}' differs from the data shipped model '{card.name}' was carded on "
            f"(fingerprint {_FINGERPRINTS[key][:12]}... vs {recorded['sha256'][:12]}...); its metrics will not be "
            f"the card's (another rctad synth seed or version, or another OpenCV JPEG encoder?)")
