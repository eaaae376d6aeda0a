"""The same bytes on any x86-64 CPU (issue 32, point 5), tested as far as one machine allows: a tiny
set is written twice in subprocesses, once plain and once with the run-time SIMD dispatch of numpy,
OpenBLAS, OpenCV (its own kernels and IPP) and libjpeg-turbo switched off by their environment
switches, and every file's sha256 must match; then `rctad synth --check` against a reference recorded
in a temporary folder. A machine without AVX-512 cannot run the AVX-512 paths (docs/guarantees.md)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rctad.errors import UserError
from rctad.synth.digests import REFERENCE_ENV, check_report, compare, report_lines, set_digests, write_reference

# 180x320: at 72x128 the code before the fix wrote the same bytes both ways; at this size 5 of 64 differed
TINY = dict(scenes=2, samples_per_scene=3, image_hw=(180, 320), seed=7, workers=1)
_WRITE = "import sys; from rctad.synth import write_dataset; write_dataset(sys.argv[1], **{kw})"


def dispatch_off_env() -> dict[str, str]:
    """Environment switches that send numpy, OpenBLAS, OpenCV and libjpeg-turbo down their baseline paths."""
    import numpy.core._multiarray_umath as mu
    found = [f for f in mu.__cpu_dispatch__ if mu.__cpu_features__.get(f)]
    return {"NPY_DISABLE_CPU_FEATURES": " ".join(found), "OPENBLAS_CORETYPE": "Nehalem",
            "OPENCV_CPU_DISABLE": "SSE4.1,SSE4.2,POPCNT,AVX,FP16,FMA3,AVX2", "OPENCV_IPP": "disabled",
            "JSIMD_FORCENONE": "1"}


def write_tiny(out: Path, extra_env: dict | None = None) -> Path:
    env = {**os.environ, **(extra_env or {})}
    subprocess.run([sys.executable, "-c", _WRITE.format(kw=repr(TINY)), str(out)], env=env, check=True,
                   capture_output=True)
    return out


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> Path:
    return write_tiny(tmp_path_factory.mktemp("bytes") / "plain")


def test_dispatch_does_not_reach_the_bytes(plain, tmp_path):
    a = set_digests(plain)
    b = set_digests(write_tiny(tmp_path / "baseline", dispatch_off_env()))
    diff = compare(a, b)
    assert len(a) > 60 and not any(diff.values()), "\n".join(report_lines(diff, first=20))


def _check(root: Path, ref: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rctad", "synth", "--check", str(root)], capture_output=True,
                          text=True, env={**os.environ, REFERENCE_ENV: str(ref)})


def test_check_against_a_recorded_reference(plain, tmp_path):
    root, ref = tmp_path / "set", tmp_path / "ref"
    shutil.copytree(plain, root)
    no_ref = _check(root, ref)
    assert no_ref.returncode == 2 and "no reference digests" in no_ref.stderr and len(no_ref.stderr.splitlines()) == 1
    write_reference(root, ref)
    assert check_report(root, ref) == (0, [f"{root}: the same bytes as the reference"])
    jpeg = sorted((root / "samples" / "CAM_FRONT").iterdir())[0]
    jpeg.write_bytes(jpeg.read_bytes() + b"\0")
    (root / "extra.txt").write_text("x")
    (root / "v1.0-mini" / "log.json").unlink()
    out = _check(root, ref)
    assert out.returncode == 1 and "1 missing, 1 extra, 1 differing" in out.stdout
    assert jpeg.relative_to(root).as_posix() in out.stdout and "v1.0-mini/log.json" in out.stdout
    with pytest.raises(UserError, match="not a complete synthetic set"):
        check_report(ref, ref)
