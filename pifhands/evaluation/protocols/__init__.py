"""Named evaluation protocols, each reproducing a published one (docs/evaluation.md has the table).

    >>> from pifhands.evaluation.protocols import evaluate_protocol, default_protocol
    >>> default_protocol("coco-wholebody")
    'coco-wholebody'
    >>> stats = evaluate_protocol("hand-pck", samples, predictions, "hand", "onehand10k")  # doctest: +SKIP

- `coco-wholebody`: the official per-part COCO-WholeBody evaluation (`wholebody`);
- `coco`: COCO's 17-keypoint AP (`wholebody.coco_keypoints`);
- `mpii-pckh`: MPII's PCKh table (`pifhands.evaluation.pck.mpii_pckh`);
- `hand-pck`: PCK at a fraction of the hand box, EPE, AUC 0–30 px (`handpck`);
- `oks-handbox`: our OKS AP with hands scaled by their own box (`pifhands.evaluation.coco`), a
  departure from the official COCO-WholeBody protocol.

Modules: `registry` (the protocols by name, `evaluate_protocol`, `score_results_file`,
`format_protocol`), `wholebody` (COCO-WholeBody and COCO), `handpck` (hand PCK, EPE, AUC). The
names below are imported on first use.
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "DATASET_DEFAULTS": "pifhands.evaluation.protocols.registry",
    "PROTOCOLS": "pifhands.evaluation.protocols.registry",
    "Protocol": "pifhands.evaluation.protocols.registry",
    "default_protocol": "pifhands.evaluation.protocols.registry",
    "evaluate_protocol": "pifhands.evaluation.protocols.registry",
    "format_protocol": "pifhands.evaluation.protocols.registry",
    "score_results_file": "pifhands.evaluation.protocols.registry",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
