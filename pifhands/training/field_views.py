"""What the fields debugger draws (`pifhands.viz.fields`): one training sample augmented as
training does, its targets, and a network's decoded fields on the very same augmented image.

    >>> view = training_view(net, image, sample, augment_config, field_config, seed=3)   # doctest: +SKIP
    >>> render_all(view, "fields/")                    # pifhands.viz.fields             # doctest: +SKIP
"""
from __future__ import annotations

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.fields.encoder import encode_sample
from pifhands.fields.meta import FieldConfig
from pifhands.skeletons import get_model
from pifhands.training.augment import AugmentConfig, augment
from pifhands.viz.fields import FieldsView


def predicted_fields(net, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Decoded fields of the network for one RGB uint8 image exactly as given (no resizing)."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))[None].float().div_(255.0)
    device = next(net.parameters()).device
    with torch.no_grad():
        f = net.fields(x.to(device))
    return f["cif"][0].cpu().numpy(), f["caf"][0].cpu().numpy()


def training_view(net, image: np.ndarray, sample: Sample, augment_config: AugmentConfig,
                  field_config: FieldConfig, seed: int = 0,
                  train: bool = True, description: str = "") -> FieldsView:
    """Augment (image, sample) as training does with `numpy.random.default_rng(seed)`, encode the
    targets and run the network on the augmented image."""
    rng = np.random.default_rng(seed)
    aug_image, aug = augment(image, sample, augment_config, rng, train=train)
    h, w = aug_image.shape[:2]
    targets = encode_sample(aug, w, h, field_config)
    cif, caf = predicted_fields(net, aug_image)
    if cif.shape[2:] != targets.cif_conf.shape[1:]:
        raise ValueError(f"network field grid {cif.shape[2:]} differs from the target grid "
                         f"{targets.cif_conf.shape[1:]}: network stride {net.stride}, "
                         f"field stride {field_config.stride}")
    return FieldsView(aug_image, aug, targets, cif, caf, int(field_config.stride), get_model(aug.model), description)
