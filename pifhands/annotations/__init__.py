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
from pifhands.annotations.sample import Annotation, Sample, samples_from_coco, samples_to_coco

__all__ = ["Annotation", "Sample", "samples_from_coco", "samples_to_coco"]
