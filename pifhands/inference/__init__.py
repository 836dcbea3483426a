"""Inference: images in, annotations out, through public steps (preprocess, forward, decode,
back to original pixels) that prediction, evaluation and the grid's field cache share.

    >>> from pifhands.inference import Predictor
    >>> predictor = Predictor("runs/hand/last.pt", long_edge=321)        # doctest: +SKIP
    >>> annotations = predictor.predict_image(rgb)                       # doctest: +SKIP

Modules: `predictor` (the steps), `thresholds` (which decoder settings are in force),
`outputs` (the per-image JSON record and atomic writes of `pifhands predict`).
"""
from pifhands.inference.predictor import ImageFields, InputBatch, Prediction, Predictor
from pifhands.inference.thresholds import resolve_decoder_config

__all__ = ["ImageFields", "InputBatch", "Prediction", "Predictor", "resolve_decoder_config"]
