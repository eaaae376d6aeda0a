"""`rctad eval --images-from` refuses a folder that is not nuScenes-C layout, or one made from another
split, in one line with exit 2, and writes nothing (the done-when list of issue 17)."""
import sys

import pytest

from conftest import small_overrides


def _main(argv, monkeypatch):
    from rctad.cli.app import main
    monkeypatch.setattr(sys, "argv", ["rctad", *argv])
    with pytest.raises(SystemExit) as exc:
        main()
    return exc.value.code


@pytest.mark.parametrize("layout, needle", [
    ((), "not nuScenes-C layout"),                    # no CAM_* folders anywhere
    (("CAM_FRONT",), "lacks CAM_FRONT/"),             # a level folder of another split / dataset
])
def test_bad_images_from_is_one_line_exit_2_nothing_written(small_checkpoint, small_dataroot, tmp_path, monkeypatch,
                                                           capsys, layout, needle):
    folder = tmp_path / "c"
    folder.mkdir()
    for name in layout:
        (folder / name).mkdir()
    out = tmp_path / "run"
    sets = [a for s in small_overrides(small_dataroot) if s.startswith("data.") for a in ("--set", s)]
    code = _main(["eval", "-c", str(small_checkpoint), "--split", "synth_val", "--images-from", str(folder),
                  "--out", str(out), *sets], monkeypatch)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


@pytest.mark.parametrize("extra, needle", [
    (["--corrupt", "Fog", "--severity", "3"], "--severity of a nuScenes-C type must be easy, mid, hard"),
    (["--corrupt", "Fog", "--severity", "mid", "--frames", "0.3"], "fixed frame and camera rules"),
    (["--corrupt", "Fog,fog"], "do not mix nuScenes-C types"),
    (["--corrupt", "Fogg"], "nuScenes-C types (levels easy / mid / hard)"),
])
def test_bad_nuscenes_c_request_is_one_line_exit_2_nothing_written(small_checkpoint, tmp_path, monkeypatch, capsys,
                                                                   extra, needle):
    out = tmp_path / "run"
    code = _main(["eval", "-c", str(small_checkpoint), "--out", str(out), *extra], monkeypatch)
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
