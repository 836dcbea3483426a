"""Ground truth and predictions in a keypoint model's space: `Annotation` (one instance),
`Sample` (one image with its instances, ignore and unlabelled regions, per-type coverage), their
COCO-style JSON round trip, the horizontal flip of both, the hand-box rule of the forearm, and the
prediction record every command writes and reads (`prediction`: `DetectionRecord`, `ImageRecord`).

    >>> from pifhands.annotations import Annotation
    >>> import numpy as np
    >>> a = Annotation("hand", np.zeros((21, 3)))
    >>> a.n_labelled
    0
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Annotation": "pifhands.annotations.sample",
    "Sample": "pifhands.annotations.sample",
    "samples_from_coco": "pifhands.annotations.sample",
    "samples_to_coco": "pifhands.annotations.sample",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
