"""Inference: images in, annotations out, through public steps (preprocess, forward, decode,
back to original pixels) that prediction, evaluation and the grid's field cache share.

    >>> from pifhands.inference import Predictor
    >>> predictor = Predictor("runs/hand/last.pt", long_edge=321)        # doctest: +SKIP
    >>> annotations = predictor.predict_image(rgb)                       # doctest: +SKIP

Modules: `predictor` (the steps), `backends` (what runs the network: PyTorch or ONNX Runtime),
`export` (the ONNX export and its metadata), `thresholds` (which decoder settings are in force),
`inputs` (the image files that paths, folders and globs name), `outputs` (the per-image prediction
record written atomically, with overlays, under safe unique names).
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it (imported on first use: the thresholds need no torch)
_PUBLIC = {
    "ImageFields": "pifhands.inference.predictor",
    "InputBatch": "pifhands.inference.predictor",
    "Prediction": "pifhands.inference.predictor",
    "Predictor": "pifhands.inference.predictor",
    "resolve_decoder_config": "pifhands.inference.thresholds",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
