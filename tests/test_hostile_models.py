"""Hostile keypoint-model files and checkpoints: each gives a one-line UserError, or works."""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import torch

from pifhands.errors import UserError
from pifhands.skeletons import KeypointModelError, load

GOOD = {"name": "toy", "keypoints": ["a", "b", "c", "d"], "bones": [["a", "b"], ["b", "c"], ["c", "d"]],
        "sigmas": [0.05] * 4, "pose": [[0, 0], [1, 0], [1, 1], [0, 1]]}

BAD_MODELS = {
    "bone to index 99": {**GOOD, "bones": [[0, 99]]},
    "bone to a missing name": {**GOOD, "bones": [["a", "zz"]]},
    "three-element bone": {**GOOD, "bones": [["a", "b", "c"]]},
    "bone not a list": {**GOOD, "bones": ["ab"]},
    "duplicate names": {**GOOD, "keypoints": ["a", "b", "a", "d"]},
    "null name": {**GOOD, "keypoints": ["a", None, "c", "d"]},
    "keypoints a string": {**GOOD, "keypoints": "abcd"},
    "sigma string": {**GOOD, "sigmas": ["x"] * 4},
    "sigma negative": {**GOOD, "sigmas": [-0.05] * 4},
    "sigma NaN": {**GOOD, "sigmas": [float("nan")] * 4},
    "pose wrong length": {**GOOD, "pose": [[0, 0]]},
    "pose entry short": {**GOOD, "pose": [[0], [1], [2], [3]]},
    "self bone": {**GOOD, "bones": [["a", "a"]]},
    "duplicate bone": {**GOOD, "bones": [["a", "b"], ["a", "b"]]},
    "missing keypoints": {k: v for k, v in GOOD.items() if k != "keypoints"},
    "missing sigmas": {k: v for k, v in GOOD.items() if k != "sigmas"},
    "not an object": [1, 2, 3],
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_malformed_keypoint_model_file_is_one_clear_error(tmp_path, case):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(BAD_MODELS[case]))
    with pytest.raises(KeypointModelError) as info:
        load(path)
    assert isinstance(info.value, UserError) and "\n" not in str(info.value)


@pytest.mark.parametrize("content", [b"", b"{not json", b"\xff\xfe\x00binary"])
def test_unreadable_keypoint_model_file(tmp_path, content):
    path = tmp_path / "m.json"
    path.write_bytes(content)
    with pytest.raises(KeypointModelError, match="m.json"):
        load(path)


def test_keypoint_model_path_is_a_folder(tmp_path):
    with pytest.raises(KeypointModelError, match="cannot read"):
        load(tmp_path)


def test_cyclic_keypoint_model_decodes():
    """A skeleton with a cycle (a closed loop of bones) is a valid model: encode, decode, AP 1."""
    from pifhands.annotations.sample import Annotation, Sample
    from pifhands.evaluation.oracle import run_oracle
    from pifhands.skeletons import from_dict, register

    register(from_dict({**GOOD, "name": "loop", "bones": [["a", "b"], ["b", "c"], ["c", "a"], ["c", "d"]]}))
    ann = Annotation("loop", [[20, 20, 2], [60, 20, 2], [40, 60, 2], [40, 90, 2]])
    stats = run_oracle([Sample(1, "a", 100, 120, "loop", [ann])], "loop")
    assert stats["AP"] > 0.99


# ---- checkpoints --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    path = tmp_path_factory.mktemp("ck") / "good.pt"
    save_checkpoint(path, net, {"model": "hand"})
    return net, path


def _junk_files(d: Path, good: Path) -> dict[str, Path]:
    data = good.read_bytes()
    files = {"zero bytes": b"", "random bytes": os.urandom(4096), "text": b"hello\n",
             "truncated": data[: len(data) // 2], "a zip of nothing": b"PK\x05\x06" + b"\x00" * 18}
    out = {}
    for name, content in files.items():
        p = d / f"{name.replace(' ', '_')}.pt"
        p.write_bytes(content)
        out[name] = p
    return out


def test_junk_checkpoints_are_one_line_errors(tmp_path, tiny):
    from pifhands.network.checkpoint import load_network, read_checkpoint

    for name, path in _junk_files(tmp_path, tiny[1]).items():
        for reader in (read_checkpoint, load_network):
            with pytest.raises(UserError) as info:
                reader(path)
            assert str(path) in str(info.value) and "\n" not in str(info.value), name


def _tampered(tiny, tmp_path, change) -> Path:
    data = torch.load(tiny[1], weights_only=True)
    change(data)
    p = tmp_path / "tampered.pt"
    torch.save(data, p)
    return p


MALFORMED = {
    "meta a string": lambda d: d.update(meta="x"),
    "no network": lambda d: d["meta"].pop("network"),
    "keypoint model data a list": lambda d: d["meta"].update(keypoint_model_data=[1]),
    "keypoint model data broken": lambda d: d["meta"]["keypoint_model_data"].update(bones=[[0, 99]]),
    "unknown backbone": lambda d: d["meta"]["network"].update(backbone="no-such-backbone"),
    "state dict a list": lambda d: d.update(state_dict=[1, 2]),
    "format version text": lambda d: d.update(format_version="one"),
    "missing weights": lambda d: d["state_dict"].pop(next(iter(d["state_dict"]))),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_checkpoint_meta_is_one_line_error(tmp_path, tiny, case):
    from pifhands.network.checkpoint import load_network

    path = _tampered(tiny, tmp_path, MALFORMED[case])
    with pytest.raises(UserError) as info:
        load_network(path)
    assert "\n" not in str(info.value)


def test_weights_of_another_model_name_the_mismatch(tmp_path, tiny):
    from pifhands.network.checkpoint import load_weights
    from pifhands.network.model import create_network

    other = create_network("hand-body-nzl", backbone="compact-tiny")
    with pytest.raises(UserError, match="do not fit"):
        load_weights(other, tiny[0].state_dict(), "good.pt")


def test_pickled_object_is_refused(tmp_path):
    from pifhands.network.checkpoint import read_checkpoint

    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    path = tmp_path / "evil.pt"
    torch.save({"format": "pifhands-checkpoint", "x": Evil()}, path)
    with pytest.raises(UserError):
        read_checkpoint(path)
    assert not (tmp_path / "pwned").exists()


def test_disk_full_during_checkpoint_write_keeps_previous(tmp_path, tiny, monkeypatch):
    """torch.save fails half-way (ENOSPC): one-line error, the previous checkpoint intact, no temp file."""
    from pifhands.network import checkpoint as ck

    target = tmp_path / "last.pt"
    ck.save_checkpoint(target, tiny[0], {"model": "hand"}, epoch=1)
    before = target.read_bytes()

    def full(obj, fh, *a, **k):
        fh.write(b"\x00" * 1000)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ck.torch, "save", full)
    with pytest.raises(UserError, match="No space left.*free"):
        ck.save_checkpoint(target, tiny[0], {"model": "hand"}, epoch=2)
    assert target.read_bytes() == before
    assert ck.read_checkpoint(target)["meta"]["epoch"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]

    def torch_full(obj, fh, *a, **k):  # what torch itself raises when the disk fills
        fh.write(b"\x00" * 10)
        raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0")

    monkeypatch.setattr(ck.torch, "save", torch_full)
    with pytest.raises(UserError, match="cannot write checkpoint"):
        ck.save_checkpoint(target, tiny[0], {"model": "hand"}, epoch=3)
    assert target.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["last.pt"]


def test_cuda_device_without_gpu_is_one_line_error(monkeypatch):
    from pifhands.network.checkpoint import resolve_device

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(UserError, match="no usable CUDA GPU; use --device cpu"):
        resolve_device("cuda")
    with pytest.raises(UserError, match="unknown device"):
        resolve_device("gpu7")
    assert resolve_device("cpu").type == "cpu"
