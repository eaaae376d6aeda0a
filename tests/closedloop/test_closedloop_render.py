"""Closed loop with images: a frame drawn at a logged pose is the written set's image there (JPEG
tolerance), a checkpoint drives under a camera-crash schedule, the ego MLP drives, kill + rerun."""
import json
import os
import signal
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from rctad.closedloop.vehicle import CarState

NET_HW = (48, 160)


@pytest.fixture(scope="module")
def tiny_set(tmp_path_factory):
    from rctad.synth.writer import write_dataset
    root = tmp_path_factory.mktemp("cl") / "set"
    write_dataset(root, scenes=1, samples_per_scene=2, image_hw=(90, 160), workers=1, version="v1.0-test")
    return root


def test_a_frame_at_a_logged_pose_is_the_written_image(tiny_set):
    from rctad.closedloop.loop import Cameras
    from rctad.closedloop.model_planner import render_hw
    from rctad.data.build import load_records
    from rctad.data.frames import FrameDataset
    from rctad.data.images import ImageTransform
    from rctad.synth.writer import rebuild
    worlds, _, scenes = rebuild(1, 2, 0, "v1.0-test", textures=False)
    rec = load_records(tiny_set, "v1.0-test", "synth_val", use_cache=False)[1]
    stored = FrameDataset([rec], tiny_set, NET_HW, decode_threads=1).images(rec)      # eval's images (BGR)
    hw = render_hw(NET_HW)
    assert hw == (90, 160)
    planner = SimpleNamespace(hw=hw, crop=ImageTransform(hw, NET_HW).apply)
    ep = SimpleNamespace(scene=scenes[0], world=worlds[scenes[0].location], name="x", n_keyframes=2)
    m = rec.ego_to_global
    pose = CarState(float(m[0, 3]), float(m[1, 3]), float(np.arctan2(m[1, 0], m[0, 0])), 0.0)
    drawn, _ = Cameras(ep, planner).frame(1, pose)
    err = [np.abs(a.astype(float) - b.astype(float)).mean() for a, b in zip(drawn, stored)]
    print("mean abs error per camera", err)
    assert max(err) < 4.0, err                                                         # JPEG quality 90
    moved = CarState(pose.x + 1.5 * np.cos(pose.yaw), pose.y + 1.5 * np.sin(pose.yaw), pose.yaw, 0.0)
    off, _ = Cameras(ep, planner).frame(1, moved)
    assert np.abs(off[0].astype(float) - stored[0].astype(float)).mean() > 2 * max(err[0], 0.5)


def _short_scenario(tmp_path):
    path = tmp_path / "short.json"
    path.write_text(json.dumps({"scenarios": [{"name": "short", "type": "stationary", "location": "boston-seaport",
                                               "duration": 2.0, "time_to_collision": 1.8, "seeds": 1}]}))
    return str(path)


def test_a_checkpoint_drives_under_camera_crash_bursts(tmp_path):
    from rctad.closedloop.run import DriveRequest, run_drive
    req = DriveRequest(planner="checkpoint", checkpoint=_shipped(), out=tmp_path / "run", scenarios=_short_scenario(tmp_path),
                       corrupt="camera_crash", frames="bursts:2:4", overrides={"data.image_hw": (64, 176)})
    summary = run_drive(req, announce=None)
    row = json.loads((tmp_path / "run" / "episodes.jsonl").read_text().splitlines()[0])
    assert summary["corruption"]["type"] == "camera_crash" and summary["corruption"]["frames"] == "bursts:2:4"
    assert row["corrupted_cameras"] > 0                                                # some frames were crashed
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["network_hw"] == [64, 176] and config["render_hw"] == [99, 176]
    trace = json.loads((tmp_path / "run" / "traces" / "short-0.json").read_text())
    assert np.asarray(trace["plans"]).shape[1:] == (6, 2)


def _shipped():
    from rctad.zoo import DEFAULT_SHIPPED, resolve_checkpoint
    return resolve_checkpoint(DEFAULT_SHIPPED).path


def test_ego_mlp_planner_drives():
    import torch
    from rctad.closedloop.episode import build_episode
    from rctad.closedloop.loop import drive_episode
    from rctad.closedloop.planners import EgoMLPPlanner
    from rctad.closedloop.scenarios import load_scenarios
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(18, 12))
    with torch.no_grad():      # a net that always plans 8 m/s straight ahead
        net[0].weight.zero_()
        net[0].bias.copy_(torch.tensor([[4.0 * (i + 1), 0.0] for i in range(6)]).ravel())
    spec = next(s for s in load_scenarios("neuroncap") if s.type == "stationary")
    trace = drive_episode(build_episode(spec, 0), EgoMLPPlanner(net, "a hand-set net"))
    assert trace.collision is not None and trace.plans[-1][0] == pytest.approx([4.0, 0.0])


def test_kill_and_rerun_gives_the_same_files(tmp_path):
    cmd = [sys.executable, "-m", "rctad", "drive", "--expert", "--seeds", "1", "--only", "stationary,frontal"]
    clean = subprocess.run(cmd + ["--out", str(tmp_path / "clean")], capture_output=True, text=True)
    assert clean.returncode == 0, clean.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd + ["--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    for line in proc.stdout:                      # kill it after its first episode, while it is staging
        if line.startswith("stationary-boston/0"):
            os.kill(proc.pid, signal.SIGKILL)
            break
    proc.wait()
    time.sleep(0.1)
    assert not (out / "summary.json").exists()
    again = subprocess.run(cmd + ["--out", str(out)], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr

    def files(root):
        return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name != "timing.json"}
    assert files(out) == files(tmp_path / "clean")
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".killed")]


def test_a_checkpoint_without_a_planner_cannot_drive(tmp_path):
    import torch
    from rctad.closedloop.model_planner import CheckpointPlanner
    from rctad.config import build_config
    from rctad.errors import UserError
    from rctad.model import build_model
    from rctad.runtime import checkpoint as ckpt_io
    cfg = build_config("tiny", overrides={"planner.enabled": False})
    torch.manual_seed(0)
    path = ckpt_io.atomic_save({"format_version": ckpt_io.FORMAT_VERSION, "config": cfg.to_dict(),
                                "model": build_model(cfg).state_dict(), "stage": 2, "step": 0}, tmp_path / "p.pt")
    with pytest.raises(UserError, match="cannot drive"):
        CheckpointPlanner(path)
