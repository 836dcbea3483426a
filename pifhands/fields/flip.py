"""Horizontal flips of targets and decoded fields, consistent with the model's flip map."""
from __future__ import annotations

import numpy as np

from pifhands.skeletons import KeypointModel, get_model
from pifhands.fields.encoder import Targets


def hflip_targets(targets: Targets, model: KeypointModel | str, width: int) -> Targets:
    """Targets of the mirrored image (width - 1 must be a multiple of the stride)."""
    km = get_model(model)
    flip = np.asarray(km.flip)
    bone_target, bone_reverse = km.bone_flip()

    def mirror(a: np.ndarray) -> np.ndarray:
        return a[..., ::-1].copy()

    cif_conf = np.empty_like(targets.cif_conf)
    cif_conf[flip] = mirror(targets.cif_conf)
    cif_xy = np.empty_like(targets.cif_xy)
    cif_xy[flip] = mirror(targets.cif_xy)
    cif_xy[:, 0] = width - 1 - cif_xy[:, 0]
    cif_scale = np.empty_like(targets.cif_scale)
    cif_scale[flip] = mirror(targets.cif_scale)

    xy1, xy2 = mirror(targets.caf_xy1), mirror(targets.caf_xy2)
    s1, s2 = mirror(targets.caf_scale1), mirror(targets.caf_scale2)
    rev = bone_reverse
    xy1[rev], xy2[rev] = xy2[rev].copy(), xy1[rev].copy()
    s1[rev], s2[rev] = s2[rev].copy(), s1[rev].copy()
    out = {}
    for name, arr in (("caf_conf", mirror(targets.caf_conf)), ("caf_xy1", xy1), ("caf_xy2", xy2),
                      ("caf_scale1", s1), ("caf_scale2", s2)):
        placed = np.empty_like(arr)
        placed[bone_target] = arr
        out[name] = placed
    out["caf_xy1"][:, 0] = width - 1 - out["caf_xy1"][:, 0]
    out["caf_xy2"][:, 0] = width - 1 - out["caf_xy2"][:, 0]
    return Targets(cif_conf, cif_xy, cif_scale, **out)


def hflip_fields(cif: np.ndarray, caf: np.ndarray, model: KeypointModel | str,
                 width: int) -> tuple[np.ndarray, np.ndarray]:
    """Decoded fields of the mirrored image (for flip test-time augmentation and checks)."""
    km = get_model(model)
    flip = np.asarray(km.flip)
    bone_target, bone_reverse = km.bone_flip()
    out_cif = np.empty_like(cif)
    out_cif[flip] = cif[..., ::-1]
    out_cif[:, 1] = width - 1 - out_cif[:, 1]
    mirrored = caf[..., ::-1].copy()
    swap = np.array([0, 3, 4, 1, 2, 6, 5, 8, 7])
    mirrored[bone_reverse] = mirrored[bone_reverse][:, swap]
    out_caf = np.empty_like(caf)
    out_caf[bone_target] = mirrored
    out_caf[:, 1] = width - 1 - out_caf[:, 1]
    out_caf[:, 3] = width - 1 - out_caf[:, 3]
    return out_cif, out_caf
