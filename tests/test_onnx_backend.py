"""ONNX export and the ONNX Runtime backend: same fields as PyTorch (1e-4), metadata, predict and errors."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from pifhands.cli.main import main  # noqa: E402
from pifhands.errors import UserError  # noqa: E402
from pifhands.inference.backends import OnnxRuntimeBackend, TorchBackend, field_differences  # noqa: E402
from pifhands.inference.export import export_onnx, onnx_metadata, read_metadata  # noqa: E402
from pifhands.inference.predictor import Predictor  # noqa: E402
from pifhands.network.checkpoint import save_checkpoint  # noqa: E402
from pifhands.network.model import create_network  # noqa: E402

RECIPE = {"model": "hand", "augment": {"base_scale": 1.0},
          "decoder": {"default": {"seed_threshold": 0.005, "instance_threshold": 0.0, "keypoint_threshold": 0.0,
                                  "cif_threshold": 0.005}}}


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny hand network's checkpoint and its export by the command line."""
    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    # head weights that give the fields structure (the init's tiny ones make them nearly constant)
    with torch.no_grad():
        for p in (net.cif.conv.weight, net.caf.conv.weight):
            p.add_(0.3 * torch.randn_like(p))
    d = tmp_path_factory.mktemp("onnx")
    save_checkpoint(d / "model.pt", net, RECIPE)
    assert main(["export", "--checkpoint", str(d / "model.pt"), "--onnx", str(d / "model.onnx")]) == 0
    return d / "model.pt", d / "model.onnx"


def test_export_metadata_and_dynamic_sizes_match_pytorch(exported):
    ck, onnx_path = exported
    meta = read_metadata(onnx_path)
    assert meta["keypoint_model"] == "hand" and meta["stride"] == "8" and meta["opset"] == "17"
    assert json.loads(meta["keypoint_model_data"])["name"] == "hand"
    assert meta["cif_channels"] == "confidence,x,y,b,scale"
    assert json.loads(meta["decoder"])["seed_threshold"] == 0.005
    net = Predictor(ck).net
    # sizes other than the export's example, batch 1 and 3, non-square both ways
    absolute, relative = field_differences(net, onnx_path, [(1, 65, 201), (3, 137, 57)])
    assert absolute <= 1e-4 and relative <= 1e-6
    cif, caf = OnnxRuntimeBackend(onnx_path)(np.full((1, 97, 49, 3), 200, np.uint8))
    assert cif.shape == (1, 21, 5, 13, 7) and caf.shape == (1, 20, 9, 13, 7)


def test_predictor_onnxruntime_gives_the_torch_annotations(exported):
    ck, onnx_path = exported
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (90, 120, 3), dtype=np.uint8)
    by_torch = Predictor(ck, long_edge=129).predict_image(image)
    by_ort = Predictor(ck, long_edge=129, backend="onnxruntime", onnx_model=onnx_path).predict_image(image)
    assert len(by_torch) > 0 and len(by_torch) == len(by_ort)
    for a, b in zip(by_torch, by_ort):
        np.testing.assert_allclose(a.keypoints, b.keypoints, atol=1e-3)
        assert abs(a.score - b.score) < 1e-4


def test_backend_object_and_errors(exported, tmp_path):
    ck, onnx_path = exported
    p = Predictor(ck, backend=TorchBackend(Predictor(ck).net))
    assert p.backend.name == "torch"
    with pytest.raises(UserError, match="unknown backend"):
        Predictor(ck, backend="tensorrt")
    with pytest.raises(UserError, match="does not exist"):
        Predictor(ck, backend="onnxruntime", onnx_model=tmp_path / "missing.onnx")
    other = create_network("hand-body-nzl", backbone="compact-tiny")
    wrong = export_onnx(other, metadata=onnx_metadata(other))
    with pytest.raises(UserError, match="exported for hand-body-nzl"):
        Predictor(ck, backend="onnxruntime", onnx_model=wrong)


def test_predict_command_with_onnxruntime(exported, tmp_path):
    import cv2

    ck, onnx_path = exported
    image = np.random.default_rng(2).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), image)
    outs = {}
    for backend in ("torch", "onnxruntime"):
        out = tmp_path / backend
        argv = ["predict", str(tmp_path / "a.png"), "--checkpoint", str(ck), "-o", str(out), "--no-progress",
                "--backend", backend] + (["--onnx", str(onnx_path)] if backend == "onnxruntime" else [])
        assert main(argv) == 0
        outs[backend] = json.loads((out / "a.json").read_text())["annotations"]
    assert len(outs["torch"]) == len(outs["onnxruntime"]) > 0
    for a, b in zip(outs["torch"], outs["onnxruntime"]):
        np.testing.assert_allclose(a["keypoints"], b["keypoints"], atol=1e-2)
