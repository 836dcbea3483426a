"""The real datasets: readers of each source's own files (they register their formats when
imported), the neutral record they fill, the mapping of that record onto any keypoint model by
keypoint names, writers of the sources' on-disk layouts, and the checks of a data root.

    >>> from pifhands.datasets import load_source                                      # doctest: +SKIP
    >>> samples = load_source("mpii-nzl", "datasets/hand_labels", "hand-body-nzl")     # doctest: +SKIP

Modules: `registry` (find, detect and load: `load_source`, `load_records`), `formats` (the format
registry), `readers/*` (one per source), `records` (RawImage, RawPerson, RawHand, Coverage),
`mapping` (onto a model by names), `layouts` (writers), `checks` (`pifhands check-data`). The names
below are imported on first use.
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "DATASET_NAMES": "pifhands.datasets.registry",
    "FORMATS": "pifhands.datasets.registry",
    "register_format": "pifhands.datasets.formats",
    "detect_format": "pifhands.datasets.registry",
    "load_source": "pifhands.datasets.registry",
    "load_records": "pifhands.datasets.registry",
    "to_samples": "pifhands.datasets.mapping",
    "select_keypoints": "pifhands.datasets.mapping",
    "check_data_root": "pifhands.datasets.checks",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
