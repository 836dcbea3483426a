"""Evaluation: predictions scored against ground truth, and the tools built on it.

    >>> from pifhands.evaluation import evaluate_oks, score_predictions, run_oracle
    >>> stats = evaluate_oks(samples, predictions, "hand")                         # doctest: +SKIP

Modules: `coco` (OKS AP/AR with pycocotools, per part), `pck` (PCK, PCKh, EPE), `report` (the
metric set of a dataset), `oracle` (ground truth encoded and decoded), `networks` (a
`Predictor` over (image, sample) pairs), `fieldcache` (network fields computed once),
`grid` (decoder threshold search), `scale_scan` (AP against input and hand size),
`matching` (OKS matrices).
"""
from pifhands.evaluation.coco import evaluate_oks, evaluate_oks_parts
from pifhands.evaluation.networks import evaluate_checkpoint, evaluate_predictor
from pifhands.evaluation.oracle import run_oracle
from pifhands.evaluation.report import score_predictions

__all__ = ["evaluate_checkpoint", "evaluate_oks", "evaluate_oks_parts", "evaluate_predictor", "run_oracle",
           "score_predictions"]
