"""The oracle: encode ground truth to fields, decode them, score the result.

It measures what the encoder/decoder pair loses before any network is involved, and, with
`noise`, how gracefully the decoder degrades on imperfect fields.
"""
from __future__ import annotations

import statistics
import time
from typing import Iterable, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
from pifhands.fields.encoder import encode_sample
from pifhands.fields.oracle import canvas_size, targets_to_fields
from pifhands.fields.meta import FieldConfig
from pifhands.evaluation.coco import evaluate_oks

#: the documented default strength of --oracle-noise
DEFAULT_NOISE = 1.0


def oracle_predictions(samples: Sequence[Sample], model: str, field_config: FieldConfig = FieldConfig(),
                       decoder_config: DecoderConfig = DecoderConfig(), noise: float = 0.0, seed: int = 0,
                       progress=None) -> tuple[dict[int, list[Annotation]], list[float]]:
    """The oracle's predictions per image id, and the decoder time (ms) of every image."""
    decoder = CompositeFieldDecoder(model, field_config.stride, decoder_config)
    predictions: dict[int, list[Annotation]] = {}
    times = []
    for s in (samples if progress is None else progress(samples)):
        width, height = canvas_size(s, field_config.stride)
        targets = encode_sample(s, width, height, config=field_config)
        rng = np.random.default_rng([seed, int(s.image_id)])
        cif, caf = targets_to_fields(targets, field_config.stride, rng=rng, noise=noise)
        t0 = time.perf_counter()
        predictions[int(s.image_id)] = decoder.decode(cif, caf)
        times.append((time.perf_counter() - t0) * 1e3)
    return predictions, times


def run_oracle(samples: Iterable[Sample], model: str, field_config: FieldConfig = FieldConfig(),
               decoder_config: DecoderConfig = DecoderConfig(), noise: float = 0.0, seed: int = 0,
               progress=None, predictions_out: dict | None = None) -> dict:
    """Oracle AP/AR and decoder time per image over these samples.

    `predictions_out`, when given, receives the predictions (image id -> annotations).
    """
    samples = list(samples)
    predictions, times = oracle_predictions(samples, model, field_config, decoder_config, noise, seed, progress)
    if predictions_out is not None:
        predictions_out.update(predictions)
    stats = evaluate_oks(samples, predictions, model)
    stats.update({
        "model": model, "images": len(samples), "oracle_noise": noise,
        "decoder_ms_median": statistics.median(times) if times else 0.0,
        "decoder_ms_mean": statistics.fmean(times) if times else 0.0,
        "decoder_config": decoder_config.to_dict(), "field_config": field_config.to_dict(),
    })
    return stats
