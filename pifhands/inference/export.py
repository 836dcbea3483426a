"""ONNX export of a pose network: RGB uint8 images in, the decoded CIF/CAF fields out.

The exported graph is `FieldsModule`: the same normalisation, backbone, heads and field decoding
that `PoseNetwork.fields` runs, behind an input of raw pixels, so that a deployment needs no
PyTorch and no preprocessing code beyond resizing and padding:

- input ``images_rgb_uint8``: (N, H, W, 3) uint8, H and W dynamic (the predictor pads them to
  k * stride + 1, the sizes the field grid is defined for);
- output ``cif_decoded``: (N, K, 5, h, w) float32 = confidence, x, y, b, scale;
- output ``caf_decoded``: (N, B, 9, h, w) float32 = confidence, x1, y1, x2, y2, b1, b2, scale1, scale2
  (positions and lengths in input pixels, `pifhands.fields.meta`).

The model's ``metadata_props`` describe it (`onnx_metadata`): the keypoint model (name and full
skeleton as JSON), the network config, stride, opset, channel names, the decoder settings of the
checkpoint's recipe and the pifhands version. They are an `onnx` artefact's envelope and meta
(`pifhands._util.artefact.artefact_props`); `read_onnx_artefact` reads them back as an `Artefact`
whose meta has the values `onnx_metadata` gave (dicts, numbers, strings).

    >>> data = export_onnx(net, "model.onnx")                               # doctest: +SKIP
    >>> read_onnx_artefact(data).meta["stride"]                            # doctest: +SKIP
    8
"""
from __future__ import annotations

import io
import warnings
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn

from pifhands._util.artefact import KINDS, Artefact, artefact_props, read_artefact
from pifhands._util.atomic import write_bytes_atomic
from pifhands.errors import UserError
from pifhands.fields.meta import CAF_CHANNELS, CIF_CHANNELS
from pifhands.inference.thresholds import StoredRecipe

#: the ONNX opset the export targets (ONNX Runtime >= 1.12 runs it)
OPSET = 17
INPUT_NAME = "images_rgb_uint8"
CIF_NAME = "cif_decoded"
CAF_NAME = "caf_decoded"
KIND = "onnx"
FORMAT = "pifhands-" + KIND
FORMAT_VERSION = KINDS[KIND].version


class FieldsModule(nn.Module):
    """A pose network behind raw pixels: (N, H, W, 3) uint8 -> (decoded CIF, decoded CAF)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = pixels.permute(0, 3, 1, 2).float() / 255.0
        fields = self.net.fields(x)  # the network contract the predictor has always used
        return fields["cif"], fields["caf"]


def _require(module: str) -> Any:
    try:
        return __import__(module)
    except ImportError:
        raise UserError(f"this needs the {module} package: pip install 'pifhands[onnx]' "
                        f"(or pip install onnx onnxruntime)") from None


def onnx_metadata(net: nn.Module, recipe: Any = None, opset: int = OPSET,
                  source: str = "", decoder: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The meta of the exported model (plain data), stored in its `metadata_props` (`export_onnx`).

    `decoder`: the settings to decode with; None: those the checkpoint's roads use, the stored
    recipe's for the dataset it was trained on (`thresholds.StoredRecipe`: `recipe` is one, a typed
    training recipe or a recipe dict). The recipe's
    `decoder` section and training dataset travel too, so a reader can apply the same rule for
    another dataset.
    """
    km = net.keypoint_model
    stored = StoredRecipe.from_config(recipe)
    return {
        "keypoint_model": km.name, "keypoint_model_data": km.to_dict(),
        "n_keypoints": km.n_keypoints, "n_bones": km.n_bones,
        "network": net.config.to_dict(), "stride": int(net.stride), "opset": int(opset),
        "input": f"{INPUT_NAME}: (N, H, W, 3) uint8 RGB, H = W = k * stride + 1 padded with gray",
        "cif_channels": ",".join(CIF_CHANNELS), "caf_channels": ",".join(CAF_CHANNELS),
        "decoder": dict(decoder) if decoder is not None else stored.decoder_config().to_dict(),
        "decoder_dataset": stored.dataset or "",
        "recipe_decoder": {k: dict(v) for k, v in stored.decoder_sets.items()},
        "base_scale": stored.base_scale,
        "source_checkpoint": Path(source).name if source else "",
    }


def export_onnx(net: nn.Module, path: str | Path | None = None, opset: int = OPSET,
                metadata: Mapping[str, Any] | None = None, example_side: int = 129) -> bytes:
    """The ONNX model of `net` (dynamic batch, height and width) as bytes; written atomically to `path` if given.

    `metadata` (default `onnx_metadata(net)`) becomes the model's `metadata_props` with the artefact
    envelope (`artefact_props`)."""
    onnx = _require("onnx")
    module = FieldsModule(net).eval()
    example = torch.full((1, example_side, example_side + 8 * 4, 3), 128, dtype=torch.uint8)
    buf = io.BytesIO()
    dynamic = {INPUT_NAME: {0: "batch", 1: "height", 2: "width"},
               CIF_NAME: {0: "batch", 3: "rows", 4: "columns"}, CAF_NAME: {0: "batch", 3: "rows", 4: "columns"}}
    with warnings.catch_warnings():
        # the TorchScript exporter (dynamo=False: no onnxscript needed) warns of its deprecation and of
        # shape arithmetic it records as constants where the input sizes make them so (checked by the tests)
        warnings.simplefilter("ignore")
        with torch.no_grad():
            torch.onnx.export(module, (example,), buf, dynamo=False, input_names=[INPUT_NAME],
                              output_names=[CIF_NAME, CAF_NAME], opset_version=opset, dynamic_axes=dynamic,
                              do_constant_folding=True)
    model = onnx.load_from_string(buf.getvalue())
    meta = dict(metadata if metadata is not None else onnx_metadata(net, opset=opset))
    meta["opset"] = int(opset)
    del model.metadata_props[:]
    for key, value in artefact_props(KIND, meta).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = str(key), str(value)
    model.doc_string = f"pifhands {meta.get('keypoint_model', '')} pose network: RGB uint8 images -> decoded CIF/CAF"
    docs = {CIF_NAME: "(N, K, 5, h, w): " + ", ".join(CIF_CHANNELS),
            CAF_NAME: "(N, B, 9, h, w): " + ", ".join(CAF_CHANNELS)}
    for output in model.graph.output:
        output.doc_string = docs.get(output.name, "")
    model.graph.input[0].doc_string = "(N, H, W, 3) uint8 RGB"
    data = model.SerializeToString()
    if path is not None:
        write_bytes_atomic(Path(path), data)
    return data


def read_onnx_artefact(model: str | Path | bytes) -> Artefact:
    """The envelope and meta of an exported model (a file or its bytes), older exports included."""
    return read_artefact(model, KIND)


def read_metadata(model: str | Path | bytes) -> dict[str, str]:
    """The raw `metadata_props` strings of an exported model (a file or its bytes)."""
    onnx = _require("onnx")
    proto = onnx.load_from_string(model) if isinstance(model, bytes) else onnx.load(str(model))
    return {p.key: p.value for p in proto.metadata_props}

