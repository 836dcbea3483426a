"""The readers of the real datasets, one module per source; each registers its formats
(`pifhands.datasets.formats.register_format`) when imported, and this package imports them all."""
from pifhands.datasets.readers import mpii, cmu_hands, panoptic, coco  # noqa: F401  (order: the FORMATS listing)
