"""`pifhands ring-size` end to end on a folder of frames with 16-bit PNG depth maps."""
from __future__ import annotations

import json

import pytest

from pifhands.cli.main import main
from pifhands.ringsize.synth import RingHandConfig, render_frames, write_frames


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    out = tmp_path_factory.mktemp("capture")
    frames = render_frames(RingHandConfig(ring_width_mm=19.0, noise_mm_at_50cm=1.0), 5, seed=11)
    paths = write_frames(out, frames)
    no3d = write_frames(out / "no3d", frames, with_3d=False)
    return paths, no3d["predictions"]


def test_ring_size_command_on_a_folder(capture, tmp_path, capsys):
    paths, _ = capture
    out = tmp_path / "ring.json"
    rc = main(["ring-size", str(paths["images"]), "--depth", str(paths["depth"]), "--intrinsics",
               str(paths["intrinsics"]), "--predictions", str(paths["predictions"]), "--json", str(out)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["frames_total"] == 5 and data["frames_ok"] + data["frames_failed"] == 5
    assert data["frames_ok"] >= 2 and abs(data["width_mm"] - 19.0) < 1.0
    assert data["inner_circumference_mm"] == pytest.approx(3.14159265 * data["width_mm"], abs=2e-3)
    assert {"iso_8653", "us", "uk", "thesis_diameter_mm", "median", "thesis", "spread"} <= set(data)
    for f in data["frames"]:
        assert f["status"] in ("ok", "failed") and (f["width_mm"] is None) == (f["status"] == "failed")
        assert f["status"] == "ok" or f["reason"]
    assert "ISO 8653" in capsys.readouterr().out


def test_ring_size_lifts_2d_keypoints_and_checks_the_side(capture, tmp_path):
    paths, no3d = capture
    common = [str(paths["images"]), "--depth", str(paths["depth"]), "--intrinsics", str(paths["intrinsics"]),
              "--predictions", str(no3d)]
    out = tmp_path / "right.json"
    assert main(["ring-size", *common, "--hand", "right", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["frames_ok"] >= 2 and abs(data["width_mm"] - 19.0) < 1.5
    left = tmp_path / "left.json"
    assert main(["ring-size", *common, "--hand", "left", "--json", str(left)]) == 1  # the hand is a right one
    assert all(f["reason"].startswith("no-finger") for f in json.loads(left.read_text())["frames"])


def test_ring_size_errors(capture, tmp_path, capsys):
    paths, _ = capture
    rc = main(["ring-size", str(paths["images"]), "--depth", str(tmp_path / "nowhere"), "--intrinsics",
               str(paths["intrinsics"]), "--predictions", str(paths["predictions"])])
    assert rc == 2 and "neither a depth map nor a folder" in capsys.readouterr().err


def test_ring_size_with_a_checkpoint_runs_the_2d_network(capture, tmp_path):
    import torch

    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    paths, _ = capture
    torch.manual_seed(0)
    ck = tmp_path / "hand.pt"
    save_checkpoint(ck, create_network("hand", backbone="compact-tiny").eval(),
                    {"model": "hand", "augment": {"base_scale": 0.5}})
    out = tmp_path / "net.json"
    rc = main(["ring-size", str(paths["images"]), "--depth", str(paths["depth"]), "--intrinsics",
               str(paths["intrinsics"]), "--checkpoint", str(ck), "--no-hand-zoom", "--json", str(out)])
    data = json.loads(out.read_text())
    assert data["frames_total"] == 5
    # an untrained network: whatever it finds is measured or reported, never silently averaged
    assert rc == (0 if data["frames_ok"] else 1)
    assert all(f["status"] == "ok" or f["reason"] for f in data["frames"])
