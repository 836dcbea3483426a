"""One artefact format for every file pifhands writes: round trips of each kind, the files written
before the format still load, wrong kinds and newer formats are clear one-line errors, and
everything reads with `torch.load(..., weights_only=True)`."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from pifhands import __version__
from pifhands._util.artefact import (KINDS, Artefact, artefact_dict, artefact_from_dict, artefact_from_props,
                                     artefact_props, read_artefact, write_artefact, write_artefact_dict)
from pifhands.errors import UserError
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.network import HandZoomNet, zoom_meta
from pifhands.handzoom.stage import HandZoom, save_zoom, zoom_state
from pifhands.lifter.checkpoint import REFERENCE_BONE_RATIO, LifterBundle, load_lifter, save_lifter
from pifhands.lifter.graph import adjacency, normalised_adjacency
from pifhands.lifter.network import LifterConfig, create_lifter
from pifhands.network.checkpoint import load_network, network_meta, read_checkpoint, save_checkpoint
from pifhands.network.model import create_network
from pifhands.skeletons import get_model


@pytest.fixture(scope="module")
def pose_net():
    torch.manual_seed(0)
    return create_network("hand", backbone="compact-tiny").eval()


@pytest.fixture(scope="module")
def zoom_net():
    torch.manual_seed(1)
    net = HandZoomNet(ZoomConfig(), np.random.default_rng(0).uniform(10, 50, (21, 2)))
    with torch.no_grad():
        net.head.bias.normal_()
    return net.eval()


@pytest.fixture(scope="module")
def lifter_bundle():
    torch.manual_seed(2)
    config = LifterConfig(hidden=8, blocks=1)
    net = create_lifter(config, normalised_adjacency(adjacency(get_model("hand"))))
    return LifterBundle(config, get_model("hand"), net.state_dict(), {"steps": 3}, 190.0)


def _same_state(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _zoom_outputs(zoom: HandZoom, net: HandZoomNet) -> None:
    x = torch.rand(2, 3, net.config.crop_size, net.config.crop_size, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        np.testing.assert_allclose(zoom.net(x)["xy"].numpy(), net(x)["xy"].numpy(), atol=1e-6)


# ---- the format itself ----------------------------------------------------------------------------
def test_write_and_read_an_artefact_of_each_torch_kind(tmp_path):
    for kind in ("checkpoint", "hand-zoom", "lifter"):
        path = tmp_path / f"{kind}.pt"
        write_artefact(path, kind, {"name": kind, "sizes": [1, 2.5]}, {"state_dict": {"w": torch.arange(3.0)}})
        raw = torch.load(path, weights_only=True)
        assert raw["format"] == f"pifhands-{kind}" and raw["format_version"] == KINDS[kind].version
        assert raw["pifhands_version"] == __version__ and raw["meta"] == {"name": kind, "sizes": [1, 2.5]}
        art = read_artefact(path, kind)
        assert isinstance(art, Artefact) and (art.kind, art.format_version) == (kind, KINDS[kind].version)
        assert art.meta == {"name": kind, "sizes": [1, 2.5]} and art.pifhands_version == __version__
        assert torch.equal(art.payload["state_dict"]["w"], torch.arange(3.0))
        assert read_artefact(path).kind == kind  # any kind
    assert not list(tmp_path.glob(".*.tmp"))


def test_the_writer_refuses_what_is_no_artefact(tmp_path):
    with pytest.raises(ValueError, match="envelope"):
        artefact_dict("checkpoint", {}, {"meta": 1})
    with pytest.raises(ValueError, match="unknown artefact kind"):
        artefact_dict("scene", {}, {})
    with pytest.raises(ValueError, match="format 1 to"):
        artefact_dict("lifter", {}, {}, format_version=KINDS["lifter"].version + 1)
    with pytest.raises(UserError, match="not a pifhands"):
        write_artefact_dict(tmp_path / "x.pt", {"state_dict": {}})
    assert not (tmp_path / "x.pt").exists()


def test_props_carry_the_same_meta_typed():
    meta = {"keypoint_model": "hand", "network": {"backbone": "compact-tiny", "widths": [8, 16]}, "stride": 8,
            "base_scale": 0.5, "note": "{not json}", "flag": True, "nothing": None}
    props = artefact_props("onnx", meta)
    assert all(isinstance(v, str) for v in props.values())
    assert props["format"] == "pifhands-onnx" and props["stride"] == "8" and props["note"] == "{not json}"
    art = artefact_from_props(props, "onnx")
    assert (art.kind, art.format_version, art.meta) == ("onnx", KINDS["onnx"].version, meta)
    with pytest.raises(ValueError, match="envelope"):
        artefact_props("onnx", {"format_version": 3})


# ---- round trips through the package's own writers and readers -----------------------------------
def test_checkpoint_round_trip_with_a_nested_zoom_entry(tmp_path, pose_net, zoom_net):
    path = tmp_path / "last.pt"
    save_checkpoint(path, pose_net, {"model": "hand"}, epoch=2)
    data = torch.load(path, weights_only=True)
    data["hand_zoom"] = zoom_state(zoom_net, steps=5)  # what a run's last.pt holds
    write_artefact_dict(path, data)
    art = read_artefact(path, "checkpoint")
    assert art.meta["epoch"] == 2 and art.meta["keypoint_model"] == "hand"
    assert set(art.payload) == {"state_dict", "ema_state_dict", "train_state", "hand_zoom"}
    assert artefact_from_dict(art.payload["hand_zoom"], "hand-zoom").meta["steps"] == 5
    content = read_checkpoint(path)
    assert content["meta"] == art.meta and _same_state(content["state_dict"], pose_net.state_dict())
    x = torch.rand(1, 3, 65, 65)
    with torch.no_grad():
        assert torch.equal(load_network(path)(x)["cif"], pose_net(x)["cif"])
    _zoom_outputs(HandZoom.from_checkpoint(content), zoom_net)
    _zoom_outputs(HandZoom.from_file(path), zoom_net)


def test_zoom_file_round_trip(tmp_path, zoom_net):
    path = tmp_path / "hand_zoom.pt"
    save_zoom(path, zoom_net, sizes={"side_per_scale": 2.0})
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "pifhands-hand-zoom" and raw["meta"]["sizes"] == {"side_per_scale": 2.0}
    zoom = HandZoom.from_file(path)
    assert zoom.sizes == {"side_per_scale": 2.0}
    _zoom_outputs(zoom, zoom_net)
    _zoom_outputs(HandZoom.from_state(raw), zoom_net)


def test_lifter_round_trip(tmp_path, lifter_bundle):
    path = tmp_path / "sub" / "lifter.pt"
    save_lifter(lifter_bundle, path)
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "pifhands-lifter" and raw["format_version"] == 2 and "version" not in raw
    assert raw["meta"]["name"] == "lifter-graph" and set(raw) == {"format", "format_version", "pifhands_version",
                                                                   "meta", "state_dict"}
    back = load_lifter(path)
    assert back.lifter == lifter_bundle.lifter and back.model.keypoints == lifter_bundle.model.keypoints
    assert back.training == {"steps": 3} and back.hand_length_mm == 190.0
    assert _same_state(back.state_dict, lifter_bundle.state_dict)


# ---- files written before the format ----------------------------------------------------------------
def test_a_checkpoint_and_zoom_entry_as_written_before_still_load(tmp_path, pose_net, zoom_net):
    old_zoom = {"format": "pifhands-hand-zoom", "format_version": 1, "meta": {**zoom_meta(zoom_net), "steps": 3},
                "state_dict": {k: v.detach().clone() for k, v in zoom_net.state_dict().items()}}
    old = {"format": "pifhands-checkpoint", "format_version": 1, "pifhands_version": "0.1.0",
           "meta": network_meta(pose_net, {"model": "hand"}, epoch=4),
           "state_dict": {k: v.detach().clone() for k, v in pose_net.state_dict().items()},
           "ema_state_dict": None, "train_state": None, "hand_zoom": old_zoom}
    path = tmp_path / "old_last.pt"
    torch.save(old, path)
    content = read_checkpoint(path)
    assert content["meta"]["epoch"] == 4 and content["format_version"] == 1
    x = torch.rand(1, 3, 65, 65)
    with torch.no_grad():
        assert torch.equal(load_network(path)(x)["cif"], pose_net(x)["cif"])
    _zoom_outputs(HandZoom.from_checkpoint(content), zoom_net)
    zoom_file = tmp_path / "old_hand_zoom.pt"  # a hand_zoom.pt: the entry on its own, no pifhands_version
    torch.save(old_zoom, zoom_file)
    art = read_artefact(zoom_file, "hand-zoom")
    assert (art.format_version, art.pifhands_version, art.meta["steps"]) == (1, "", 3)
    _zoom_outputs(HandZoom.from_file(zoom_file), zoom_net)


def test_a_lifter_file_with_version_still_loads(tmp_path, lifter_bundle):
    old = {"format": "pifhands-lifter", "version": 1, "name": "lifter-graph",
           "lifter": lifter_bundle.lifter.to_dict(), "skeleton": lifter_bundle.model.to_dict(),
           "reference_bone": ["wrist", "middle1"], "root": "palm centre 0.5 (wrist + middle1)",
           "hand_length_mm": 175.0, "reference_bone_ratio": REFERENCE_BONE_RATIO,
           "training": {"steps": 9}, "state_dict": dict(lifter_bundle.state_dict)}
    path = tmp_path / "old_lifter.pt"
    torch.save(old, path)
    art = read_artefact(path, "lifter")
    assert art.format_version == 1 and art.meta["name"] == "lifter-graph" and set(art.payload) == {"state_dict"}
    assert "version" not in art.meta and "state_dict" not in art.meta
    back = load_lifter(path)
    assert back.hand_length_mm == 175.0 and back.training == {"steps": 9}
    assert _same_state(back.state_dict, lifter_bundle.state_dict)
    torch.save({**old, "version": KINDS["lifter"].version + 1}, path)
    with pytest.raises(UserError, match="newer pifhands"):
        load_lifter(path)


def _old_onnx_props(net) -> dict[str, str]:
    """The metadata strings every ONNX export held before json_keys."""
    km = net.keypoint_model
    return {"format": "pifhands-onnx", "format_version": "1", "pifhands_version": "0.1.0",
            "keypoint_model": km.name, "keypoint_model_data": json.dumps(km.to_dict()),
            "n_keypoints": str(km.n_keypoints), "n_bones": str(km.n_bones),
            "network": json.dumps(net.config.to_dict()), "stride": str(net.stride), "opset": "17",
            "input": "images_rgb_uint8: (N, H, W, 3) uint8 RGB", "cif_channels": "confidence,x,y,b,scale",
            "decoder": json.dumps({"seed_threshold": 0.2}), "decoder_dataset": "synthetic",
            "recipe_decoder": json.dumps({"default": {"seed_threshold": 0.1}}), "base_scale": "1.0",
            "source_checkpoint": "last.pt"}


def test_onnx_metadata_as_written_before_reads_into_the_same_meta(pose_net):
    art = artefact_from_props(_old_onnx_props(pose_net), "onnx", "old.onnx")
    meta = art.meta
    assert (art.kind, art.format_version) == ("onnx", 1)
    assert meta["keypoint_model_data"] == pose_net.keypoint_model.to_dict()
    assert meta["network"] == pose_net.config.to_dict() and meta["stride"] == pose_net.stride == 8
    assert meta["n_keypoints"] == 21 and meta["base_scale"] == 1.0 and meta["opset"] == 17
    assert meta["decoder"] == {"seed_threshold": 0.2} and meta["recipe_decoder"]["default"]["seed_threshold"] == 0.1
    assert meta["cif_channels"] == "confidence,x,y,b,scale" and meta["source_checkpoint"] == "last.pt"
    # the pose checkpoint's meta and the ONNX model's meta describe the network the same way
    assert {k: meta[k] for k in ("keypoint_model", "keypoint_model_data", "network")} == \
        {k: v for k, v in network_meta(pose_net).items() if k in ("keypoint_model", "keypoint_model_data", "network")}


def test_onnx_files_old_and_new_read_the_same(tmp_path, pose_net):
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxruntime")
    from pifhands.inference.backends import OnnxRuntimeBackend
    from pifhands.inference.export import export_onnx, onnx_metadata, read_onnx_artefact

    data = export_onnx(pose_net, tmp_path / "new.onnx", metadata=onnx_metadata(pose_net, {"model": "hand"}))
    new = read_onnx_artefact(tmp_path / "new.onnx")
    assert read_onnx_artefact(data).meta == read_artefact(data, "onnx").meta == new.meta
    assert (new.kind, new.format_version, new.meta["stride"], new.meta["n_bones"]) == ("onnx", 1, 8, 20)
    assert new.meta["network"] == pose_net.config.to_dict()
    proto = onnx.load_from_string(data)
    del proto.metadata_props[:]
    for key, value in _old_onnx_props(pose_net).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    (tmp_path / "old.onnx").write_bytes(proto.SerializeToString())
    old = read_onnx_artefact(tmp_path / "old.onnx")
    for key in ("keypoint_model", "keypoint_model_data", "network", "stride", "n_keypoints", "n_bones", "opset"):
        assert old.meta[key] == new.meta[key], key
    backend = OnnxRuntimeBackend(tmp_path / "old.onnx")
    backend.check_matches(pose_net)  # the old metadata still identifies its network
    assert backend.artefact.meta["stride"] == 8


# ---- clear errors --------------------------------------------------------------------------------------
def test_a_file_of_another_kind_names_what_it_is_and_how_to_use_it(tmp_path, pose_net, lifter_bundle, zoom_net):
    lifter, ck, zoom = tmp_path / "lifter.pt", tmp_path / "ck.pt", tmp_path / "hand_zoom.pt"
    save_lifter(lifter_bundle, lifter)
    save_checkpoint(ck, pose_net, {"model": "hand"})
    save_zoom(zoom, zoom_net)
    with pytest.raises(UserError, match=r"is a lifter file, not a pose checkpoint; give it as --lifter") as info:
        read_checkpoint(lifter)
    assert str(lifter) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(UserError, match="is a lifter file, not a pose checkpoint"):
        load_network(lifter)
    with pytest.raises(UserError, match="is a pose checkpoint, not a lifter file; give it as --checkpoint"):
        load_lifter(ck)
    with pytest.raises(UserError, match="is a hand zoom network, not a pose checkpoint"):
        read_checkpoint(zoom)
    with pytest.raises(UserError, match="is a lifter file, not a hand zoom network or pose checkpoint"):
        HandZoom.from_file(lifter)
    with pytest.raises(UserError, match="without a hand zoom network"):
        HandZoom.from_file(ck)
    with pytest.raises(UserError, match="not a hand zoom network.*--no-hand-zoom"):
        HandZoom.from_state(torch.load(lifter, weights_only=True))
    props = artefact_props("onnx", {"stride": 8})
    with pytest.raises(UserError, match="is an ONNX model, not a pose checkpoint; give it as --onnx"):
        artefact_from_props(props, "checkpoint", "m.onnx")
    torch.save({"state_dict": {}}, tmp_path / "plain.pt")
    with pytest.raises(UserError, match="not a pifhands lifter file"):
        load_lifter(tmp_path / "plain.pt")
    with pytest.raises(UserError, match="unknown to this pifhands"):
        artefact_from_dict({"format": "pifhands-scene", "format_version": 1, "meta": {}})
    with pytest.raises(UserError, match="does not exist"):
        read_artefact(tmp_path / "missing.pt", "checkpoint")


def test_a_newer_format_says_so_for_every_kind(tmp_path, pose_net, zoom_net):
    for kind in ("checkpoint", "hand-zoom", "lifter"):
        data = artefact_dict(kind, {"x": 1}, {"state_dict": {}})
        data.update(format_version=KINDS[kind].version + 1, pifhands_version="9.0")
        path = tmp_path / f"{kind}.pt"
        torch.save(data, path)
        with pytest.raises(UserError, match=r"written by a newer pifhands \(pifhands 9\.0\).*upgrade pifhands") \
                as info:
            read_artefact(path, kind)
        assert str(path) in str(info.value)
    with pytest.raises(UserError, match="written by a newer pifhands"):
        read_checkpoint(tmp_path / "checkpoint.pt")
    with pytest.raises(UserError, match="written by a newer pifhands"):
        load_lifter(tmp_path / "lifter.pt")
    entry = zoom_state(zoom_net)
    entry["format_version"] = KINDS["hand-zoom"].version + 1
    with pytest.raises(UserError, match="newer pifhands.*--no-hand-zoom"):
        HandZoom.from_state(entry)
    props = artefact_props("onnx", {"stride": 8})
    props["format_version"] = str(KINDS["onnx"].version + 1)
    with pytest.raises(UserError, match="written by a newer pifhands"):
        artefact_from_props(props, "onnx")
    with pytest.raises(UserError, match="malformed pose checkpoint"):
        artefact_from_dict({"format": "pifhands-checkpoint", "format_version": "one", "meta": {}}, "checkpoint")


def test_objects_other_than_tensors_are_refused_unread(tmp_path):
    class Evil:
        def __reduce__(self):
            return (os.system, ("touch " + str(tmp_path / "pwned"),))

    path = tmp_path / "evil.pt"
    torch.save({"format": "pifhands-lifter", "format_version": 2, "meta": {}, "x": Evil()}, path)
    with pytest.raises(UserError, match="refused unread"):
        read_artefact(path, "lifter")
    assert not (tmp_path / "pwned").exists()


def test_every_file_the_writers_write_loads_with_weights_only(tmp_path, pose_net, zoom_net, lifter_bundle):
    save_checkpoint(tmp_path / "a.pt", pose_net, {"model": "hand"}, ema_state=pose_net.state_dict(),
                    train_state={"epoch": 1, "rng": {"torch": torch.get_rng_state()}})
    save_zoom(tmp_path / "b.pt", zoom_net, sizes={"side_per_forearm": 1.5})
    save_lifter(lifter_bundle, tmp_path / "c.pt")
    for name in ("a.pt", "b.pt", "c.pt"):
        data = torch.load(tmp_path / name, weights_only=True)
        assert isinstance(data, dict) and data["format"].startswith("pifhands-")
        assert isinstance(data["meta"], dict)
        json.dumps(data["meta"])  # the meta is plain data


def test_read_artefact_takes_bytes(tmp_path, lifter_bundle):
    path = tmp_path / "l.pt"
    save_lifter(lifter_bundle, path)
    art = read_artefact(Path(path).read_bytes(), "lifter")
    assert art.kind == "lifter" and art.meta["hand_length_mm"] == 190.0
