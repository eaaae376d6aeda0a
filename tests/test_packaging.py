"""Packaging: every package folder is declared, and a non-editable install works outside the checkout."""
import os
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MAPPED = {"rctad": "rctad", "rctad.cli": "cli", "rctad.corruptions": "corruptions", "rctad.reports": "reports"}


def _declared():
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])


def test_every_package_folder_is_declared():
    found = set()
    for name, folder in MAPPED.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder)
            found.add(".".join([name, *rel.parts]) if rel.parts else name)
    assert found == _declared(), f"add to pyproject packages: {sorted(found - _declared())}; stale: {sorted(_declared() - found)}"


def test_non_editable_install_imports_namespaced_folders(tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(ROOT)], check=True, cwd=tmp_path)
    assert not (target / "cli").exists() and not (target / "reports").exists()  # no generic top-level names
    env = {**os.environ, "PYTHONPATH": str(target)}
    code = "import rctad, rctad.cli.app, rctad.corruptions, rctad.reports; print(rctad.__file__)"
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True, check=True)
    assert str(target) in out.stdout
    help_out = subprocess.run([sys.executable, "-m", "rctad", "--help"], env=env, cwd=tmp_path, capture_output=True, text=True)
    assert help_out.returncode == 0 and "train" in help_out.stdout
