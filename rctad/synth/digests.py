"""Per-file sha256 digests of a written synthetic set, the reference digests shipped in the package,
and their comparison (`rctad synth --check`).

A set's digests map every file's path relative to the dataroot to its sha256, truncated to
DIGEST_HEX hex digits (64 bits: enough to tell files apart, small enough to ship). The completion
marker (it holds the writing time) and the `.rctad_cache` folder are left out. The reference of a
parameter set lives in `reference_digests/<params key>.json`; RCTAD_REFERENCE_DIGESTS (or the
`reference_dir` argument) points elsewhere, for tests and for recording.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from rctad.errors import UserError

DIGEST_HEX = 16
SKIPPED = ("rctad_synth.json", ".rctad_cache")
REFERENCE_ENV = "RCTAD_REFERENCE_DIGESTS"
PARAM_KEYS = ("version", "seed", "scenes", "samples_per_scene", "image_hw", "other_categories")


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:DIGEST_HEX]


def set_digests(root) -> dict[str, str]:
    """{relative path: truncated sha256} of every file of the set at `root`, sorted by path."""
    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and rel.parts[0] not in SKIPPED:
            out[rel.as_posix()] = file_digest(p)
    return out


def compare(reference: dict[str, str], actual: dict[str, str]) -> dict[str, list[str]]:
    """{"missing": in the reference only, "extra": in the set only, "differing": both, other bytes}."""
    return {"missing": sorted(set(reference) - set(actual)),
            "extra": sorted(set(actual) - set(reference)),
            "differing": sorted(k for k in set(reference) & set(actual) if reference[k] != actual[k])}


def params_key(summary: dict) -> str:
    """A file name for the parameters of a set, from its completion marker's summary."""
    h, w = summary["image_hw"]
    others = "" if summary.get("other_categories", True) else "-no-others"
    return (f"{summary['version']}-seed{summary['seed']}-{summary['scenes']}x{summary['samples_per_scene']}"
            f"-{h}x{w}{others}")


def reference_dir(override=None) -> Path:
    if override is not None:
        return Path(override)
    env = os.environ.get(REFERENCE_ENV)
    return Path(env) if env else Path(__file__).with_name("reference_digests")


def write_reference(root, override=None) -> Path:
    """Record the digests of the set at `root` as the reference for its parameters."""
    from rctad.synth.writer import read_summary
    summary = read_summary(root)
    path = reference_dir(override) / f"{params_key(summary)}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"params": {k: summary.get(k) for k in PARAM_KEYS}, "digest_hex": DIGEST_HEX, "files": set_digests(root)}
    path.write_text(json.dumps(body, indent=1, sort_keys=True) + "\n")
    return path


def load_reference(summary: dict, override=None) -> dict[str, str]:
    path = reference_dir(override) / f"{params_key(summary)}.json"
    if not path.is_file():
        raise UserError(f"no reference digests for these parameters ({params_key(summary)}) in {path.parent}")
    return json.loads(path.read_text())["files"]


def check_set(root, override=None) -> dict[str, list[str]]:
    """Compare the set at `root` with the reference for its parameters (UserError: no set / no reference)."""
    from rctad.synth.writer import read_summary
    summary = read_summary(root)
    return compare(load_reference(summary, override), set_digests(root))


def check_report(root, override=None) -> tuple[int, list[str]]:
    """`rctad synth --check`: (exit status 0 identical / 1 different, lines to print)."""
    diff = check_set(root, override)
    head = f"{root}: " + ("the same bytes as the reference" if not any(diff.values()) else "differs from the reference")
    return (1 if any(diff.values()) else 0), [head] + (report_lines(diff) if any(diff.values()) else [])


def report_lines(diff: dict[str, list[str]], first: int = 5) -> list[str]:
    """Human-readable lines: counts, then the first few paths of each kind."""
    if not any(diff.values()):
        return ["no file differs"]
    lines = [", ".join(f"{len(v)} {k}" for k, v in diff.items())]
    for kind, paths in diff.items():
        lines += [f"  {kind}: {p}" for p in paths[:first]]
        if len(paths) > first:
            lines.append(f"  {kind}: ... and {len(paths) - first} more")
    return lines
