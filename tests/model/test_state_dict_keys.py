"""The parameter names and shapes of the model, against the list committed in tests/data/: a checkpoint
trained by an earlier version must keep loading strictly. The lists were written by the code before
the params refactor (issue 18); regenerate them only when a change of the parameters is intended
(and FORMAT_VERSION in rctad/runtime/checkpoint.py is bumped):

    python tests/model/test_state_dict_keys.py --write
"""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

from rctad.config import build_config
from rctad.model import build_model

DATA = Path(__file__).resolve().parents[1] / "data"
PRESETS = ("tiny", "tiny-synth")


def state_dict_lines(preset: str) -> list[str]:
    model = build_model(build_config(preset))
    return [f"{k} {tuple(v.shape)}" for k, v in model.state_dict().items()]


@pytest.mark.parametrize("preset", PRESETS)
def test_state_dict_keys_and_shapes_are_unchanged(preset):
    expected = (DATA / f"state_dict_{preset}.txt").read_text().splitlines()
    got = state_dict_lines(preset)
    assert len(got) == len(expected) and got == expected, (
        f"state_dict of '{preset}' changed: missing {sorted(set(expected) - set(got))[:5]}, "
        f"new {sorted(set(got) - set(expected))[:5]}")


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    for name in PRESETS:
        (DATA / f"state_dict_{name}.txt").write_text("\n".join(state_dict_lines(name)) + "\n")
