"""Backends: what maps a preprocessed batch (N, H, W, 3) uint8 to the decoded fields (CIF, CAF).

`Predictor` calls its backend in `forward`; everything before (resize, pad) and after
(decoding, zoom) is the same for every backend.

- `TorchBackend`: the PyTorch network (any device), through `export.FieldsModule`;
- `OnnxRuntimeBackend`: an exported ONNX model (`pifhands export`) in ONNX Runtime, its metadata
  read as an `onnx` artefact (`pifhands._util.artefact`).

`field_differences` compares the two on random images (what `pifhands export` checks).

    >>> backend = make_backend("onnxruntime", net, onnx_model="model.onnx")   # doctest: +SKIP
    >>> cif, caf = backend(batch.pixels)                                      # doctest: +SKIP
    >>> field_differences(net, "model.onnx", [(1, 129, 193)])                 # doctest: +SKIP
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, Sequence

import numpy as np
import torch

from pifhands._util.artefact import Artefact, artefact_from_props
from pifhands.errors import UserError
from pifhands.inference.export import CAF_NAME, CIF_NAME, INPUT_NAME, KIND, FieldsModule, export_onnx, onnx_metadata

#: the names `make_backend` knows (with aliases)
BACKENDS = ("torch", "onnxruntime")
_ALIASES = {"torch": "torch", "pytorch": "torch", "onnxruntime": "onnxruntime", "ort": "onnxruntime",
            "onnx": "onnxruntime"}


class FieldBackend(Protocol):
    """Pixels (N, H, W, 3) uint8 -> decoded CIF (N, K, 5, h, w) and CAF (N, B, 9, h, w), float32 numpy."""

    name: str

    def __call__(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class TorchBackend:
    """The PyTorch network on its device."""

    name = "torch"

    def __init__(self, net: torch.nn.Module, device: str | torch.device = "cpu") -> None:
        self.device = torch.device(device)
        self.module = FieldsModule(net.to(self.device).eval()).eval()

    def __call__(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            cif, caf = self.module(torch.from_numpy(np.ascontiguousarray(pixels)).to(self.device))
            return cif.cpu().numpy(), caf.cpu().numpy()


class OnnxRuntimeBackend:
    """An exported model in an ONNX Runtime session (CPU unless `providers` say otherwise).

    `threads` None: as many intra-op threads as PyTorch uses (`torch.get_num_threads()`), so
    that both backends get the same share of the machine.
    """

    name = "onnxruntime"

    def __init__(self, model: str | Path | bytes, threads: int | None = None,
                 providers: list[str] | None = None) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise UserError("the onnxruntime backend needs the onnxruntime package: pip install 'pifhands[onnx]' "
                            "(or pip install onnxruntime)") from None
        if not isinstance(model, bytes):
            if not Path(model).is_file():
                raise UserError(f"ONNX model {model} does not exist; write one with pifhands export --onnx {model}")
            model = str(model)
        options = ort.SessionOptions()
        options.intra_op_num_threads = int(threads or torch.get_num_threads())
        options.inter_op_num_threads = 1
        options.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(model, options, providers=providers or ["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise UserError(f"ONNX Runtime cannot load {model if isinstance(model, str) else 'the model'}: "
                            f"{str(exc).splitlines()[0][:200]}") from None
        source = model if isinstance(model, str) else "the ONNX model"
        #: the raw `metadata_props` strings
        self.metadata: dict[str, str] = dict(self.session.get_modelmeta().custom_metadata_map)
        names = [o.name for o in self.session.get_outputs()]
        if [i.name for i in self.session.get_inputs()] != [INPUT_NAME] or names[:2] != [CIF_NAME, CAF_NAME]:
            raise UserError(f"{source} is not a pifhands export "
                            f"(inputs/outputs {[i.name for i in self.session.get_inputs()]} -> {names})")
        #: the model's envelope and meta (kind, format version, keypoint model, network, decoder, ...)
        self.artefact: Artefact = artefact_from_props(self.metadata, KIND, source)

    def __call__(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cif, caf = self.session.run([CIF_NAME, CAF_NAME], {INPUT_NAME: np.ascontiguousarray(pixels, dtype=np.uint8)})
        return cif, caf

    def check_matches(self, net: torch.nn.Module, source: str = "the ONNX model") -> None:
        """A UserError unless the model was exported from a network of `net`'s keypoint model and stride."""
        km = net.keypoint_model
        want = {"keypoint_model": km.name, "n_keypoints": km.n_keypoints, "n_bones": km.n_bones,
                "stride": int(net.stride)}
        got = {k: self.artefact.meta.get(k) for k in want}
        if got != want:
            raise UserError(f"{source} was exported for {got.get('keypoint_model')} (stride {got.get('stride')}), "
                            f"not for the checkpoint's {km.name} (stride {net.stride}); export it from this checkpoint")


def make_backend(spec: Any, net: torch.nn.Module, device: str | torch.device = "cpu",
                 onnx_model: str | Path | bytes | None = None, recipe: dict[str, Any] | None = None) -> FieldBackend:
    """A backend from a name ('torch', 'onnxruntime') or a backend object (returned as it is).

    'onnxruntime' runs `onnx_model` (a file or bytes, checked against `net`), or, without one,
    `net` exported in memory first (a few seconds).
    """
    if not isinstance(spec, str):
        if not callable(spec):
            raise UserError(f"backend must be one of {', '.join(BACKENDS)} or a callable, not {type(spec).__name__}")
        return spec
    name = _ALIASES.get(spec.lower())
    if name is None:
        raise UserError(f"unknown backend {spec!r}: choose one of {', '.join(BACKENDS)}")
    if name == "torch":
        return TorchBackend(net, device)
    if torch.device(device).type != "cpu":
        raise UserError("the onnxruntime backend runs on the CPU here; use --device cpu (or --backend torch)")
    if onnx_model is None:
        onnx_model = export_onnx(net.cpu().eval(), metadata=onnx_metadata(net, recipe))
    backend = OnnxRuntimeBackend(onnx_model)
    backend.check_matches(net, str(onnx_model) if not isinstance(onnx_model, bytes) else "the ONNX model")
    return backend


def field_differences(net: torch.nn.Module, model: str | Path | bytes, shapes: Sequence[tuple[int, int, int]],
                      seed: int = 0) -> tuple[float, float]:
    """The largest absolute difference between PyTorch's and ONNX Runtime's decoded fields on random
    images of the (N, H, W) `shapes`, and the largest difference relative to max(1, |value|)
    (positions are pixels: one float32 step at x = 640 is 6e-5)."""
    rng = np.random.default_rng(seed)
    torch_backend = TorchBackend(net)
    ort_backend = OnnxRuntimeBackend(model)
    absolute = relative = 0.0
    for n, h, w in shapes:
        pixels = rng.integers(0, 256, size=(n, h, w, 3), dtype=np.uint8)
        for a, b in zip(torch_backend(pixels), ort_backend(pixels)):
            if a.shape != b.shape:
                raise AssertionError(f"ONNX output shape {b.shape} differs from PyTorch's {a.shape} at {(n, h, w)}")
            d = np.abs(a.astype(np.float64) - b)
            absolute = max(absolute, float(d.max()))
            relative = max(relative, float((d / np.maximum(1.0, np.abs(a))).max()))
    return absolute, relative
