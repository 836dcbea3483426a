"""Evaluation: predictions scored against ground truth, and the tools built on it.

    >>> from pifhands.evaluation import evaluate_oks, score_predictions, run_oracle
    >>> stats = evaluate_oks(samples, predictions, "hand")                         # doctest: +SKIP

Modules: `coco` (OKS AP/AR with pycocotools, per part), `pck` (PCK, PCKh, EPE), `report` (the
metric set of a dataset), `oracle` (ground truth encoded and decoded), `networks` (a
`Predictor` over (image, sample) pairs), `fieldcache` (network fields computed once),
`grid` (decoder threshold search), `scale_scan` (AP against input and hand size),
`matching` (OKS matrices). The names below are imported on first use, so that importing one
module (say `coco`) does not load the network code.
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "evaluate_oks": "pifhands.evaluation.coco",
    "evaluate_oks_parts": "pifhands.evaluation.coco",
    "evaluate_checkpoint": "pifhands.evaluation.networks",
    "evaluate_predictor": "pifhands.evaluation.networks",
    "run_oracle": "pifhands.evaluation.oracle",
    "score_predictions": "pifhands.evaluation.report",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
