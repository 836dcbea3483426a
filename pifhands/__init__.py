"""pifhands: bottom-up multi-person 2D hand and body pose estimation with composite fields.

The public face, imported on first use (``import pifhands`` stays light):

Keypoint models (plain data; built-in names or a JSON file)::

    >>> import pifhands
    >>> pifhands.get_model("hand").n_keypoints
    21

Prediction with a trained checkpoint::

    >>> predictor = pifhands.Predictor("outputs/hand-body-nzl/last.pt")  # doctest: +SKIP
    >>> hands = predictor.predict_image(rgb)                             # doctest: +SKIP

Decoding fields directly (``cif`` (K, 5, H, W), ``caf`` (B, 9, H, W), see ``pifhands.fields.meta``)::

    >>> decoder = pifhands.CompositeFieldDecoder("hand", stride=8,
    ...                                          config=pifhands.DecoderConfig(seed_threshold=0.3))
    >>> annotations = decoder.decode(cif, caf)                            # doctest: +SKIP

A network, and a checkpoint loaded back (``torch.load(..., weights_only=True)`` underneath)::

    >>> net = pifhands.create_network("hand", backbone="compact-tiny")
    >>> net = pifhands.load_network("run/last.pt")                       # doctest: +SKIP

Evaluation: OKS AP with pycocotools, the full metric set of a dataset, and the oracle::

    >>> stats = pifhands.evaluate_oks(samples, predictions, "hand")       # doctest: +SKIP
    >>> stats = pifhands.score_predictions(samples, predictions, "hand", "synthetic")  # doctest: +SKIP
    >>> stats = pifhands.run_oracle(samples, "hand")                      # doctest: +SKIP

Everything else lives in the sub-packages named after what they hold (docs/ARCHITECTURE.md).
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC = {
    "KeypointModel": "pifhands.skeletons",
    "get_model": "pifhands.skeletons",
    "list_models": "pifhands.skeletons",
    "Annotation": "pifhands.annotations",
    "Sample": "pifhands.annotations",
    "Predictor": "pifhands.inference",
    "CompositeFieldDecoder": "pifhands.decoder",
    "DecoderConfig": "pifhands.decoder",
    "decode": "pifhands.decoder",
    "NetworkConfig": "pifhands.network",
    "create_network": "pifhands.network",
    "load_network": "pifhands.network",
    "read_checkpoint": "pifhands.network",
    "evaluate_oks": "pifhands.evaluation",
    "score_predictions": "pifhands.evaluation",
    "run_oracle": "pifhands.evaluation",
}

__all__ = sorted(_PUBLIC) + ["__version__"]

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
