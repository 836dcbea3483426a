"""The greedy composite-field decoder: seeds from CIF, growth along CAF with reverse matching.

Input: decoded fields in pixels (see `pifhands.fields.meta`). Output: a list of `Annotation`s
whose keypoints hold (x, y, confidence), best first. The settings are a `DecoderConfig` [config];
what is computed once per keypoint model is in [skeleton].

Steps (each in the module named in brackets; `CompositeFieldDecoder` composes them):
1. [cells] CIF cells above `cif_threshold` vote with their confidence into a high-resolution
   map per keypoint type (a small Gaussian splat around each predicted position).
2. [growth] Seeds are those votes whose map value at their own position exceeds
   `seed_threshold`; one seed per type and map cell is kept, and seeds are visited from the
   strongest down.
3. [growth: onebyone, or waves in crowds, same result] A seed that falls on a keypoint already claimed by an earlier
   instance (same type, within its occupancy radius) is skipped; otherwise it starts a new instance that grows along the
   bones: the strongest frontier joint connects first. A connection picks the CAF vectors whose source
   end lies near the joint (weighted by confidence and a Gaussian of the distance), takes their
   destination end, optionally refines it with nearby CIF votes, and — with reverse matching —
   accepts it only if the reverse association from there leads back to the joint.
   A new joint's confidence is sqrt(connection score x CIF map value there); growth continues
   from every joint found, weakest last.
4. [fragments] Fragment merging (`merge_fragments`): where a joint is missing, a tree skeleton
   falls apart (a hand whose wrist is not seen becomes five fingers). Two instances without a keypoint type
   in common join when they hold two joints linked by a chain of at most MERGE_MAX_HOPS bones
   through joints missing from both, no farther apart than the reference pose allows
   (`merge_slack` times the chain's length, scaled to the fragments' own bones), unless one of
   them has candidate partners that cannot all be one instance (in a crowd, pieces of two
   people stay apart rather than join crosswise).
   [scoring] Keypoint NMS: a keypoint that sits on the same-type keypoint of a higher-scoring
   instance loses its confidence. `keypoint_threshold` then zeroes low confidences (coordinates stay).
   The instance score is the score-weighted mean confidence over the keypoints that should be
   in the image: those found inside it, plus missing ones whose nearest found joint along the
   skeleton is inside it (joints reached off-frame through the association field count as
   found). A person cut by the image border is not punished for its missing half; a fragment
   of a visible hand is. With fewer than FIT_MIN_JOINTS confident joints the score is scaled by
   n / FIT_MIN_JOINTS. Instances below `instance_threshold` are dropped.
5. [scoring] With `force_complete`, joints never reached are placed where the model's reference
   pose, fitted (rotation, scale, shift) to the found joints, puts them, with confidence 0.
"""
from __future__ import annotations

import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.decoder.config import FIT_MIN_JOINTS, MERGE_MAX_HOPS, DecoderConfig
from pifhands.decoder.fragments import gap_paths, merge_fragments
from pifhands.decoder.growth import Grown, grow
from pifhands.decoder.scoring import scored_annotations
from pifhands.decoder.skeleton import SkeletonTables
from pifhands.skeletons import KeypointModel, get_model

__all__ = ["CompositeFieldDecoder", "DecoderConfig", "Grown", "decode", "FIT_MIN_JOINTS", "MERGE_MAX_HOPS"]


class CompositeFieldDecoder:
    """Decode CIF/CAF fields of one image into instances of a keypoint model.

    An instance holds its settings and what it computes once per keypoint model, nothing of
    the images it decodes: one decoder may decode any number of images, in any order.
    """

    def __init__(self, model: KeypointModel | str, stride: int = 8, config: DecoderConfig = DecoderConfig()):
        self.model = get_model(model)
        self.stride = stride
        self.config = config
        self.skeleton = SkeletonTables.of(self.model)
        self.gaps = gap_paths(self.skeleton, MERGE_MAX_HOPS)

    def __call__(self, cif: np.ndarray, caf: np.ndarray) -> list[Annotation]:
        return self.decode(cif, caf)

    def decode(self, cif: np.ndarray, caf: np.ndarray) -> list[Annotation]:
        """Steps 1-5: the instances found in one image's fields, best first."""
        return self.finish(self.grow(cif, caf))

    def grow(self, cif: np.ndarray, caf: np.ndarray) -> Grown:
        """Steps 1-3: every instance grown from the seeds above `seed_threshold`, in seed order."""
        cif = np.asarray(cif, dtype=np.float32)
        caf = np.asarray(caf, dtype=np.float32)
        self._check_fields(cif, caf)
        return grow(cif, caf, self.stride, self.skeleton, self.config)

    def finish(self, grown: Grown, seed_threshold: float | None = None, keep_all: bool = False) -> list[Annotation]:
        """Steps 4-5 on grown instances; a `seed_threshold` above the one they grew with keeps
        only the instances a decoding at that threshold would have grown (see `Grown.prefix`).

        `keep_all` returns every instance above the thresholds instead of the `max_instances`
        best; everything before that last cut (fragment merging among the `max_instances`
        strongest included) is as in a plain decoding, so cutting the result later gives it.
        """
        cfg = self.config
        instances = grown.instances
        if seed_threshold is not None and seed_threshold != grown.seed_threshold:
            instances = instances[:grown.prefix(seed_threshold)]
        if not instances:
            return []
        data = np.stack([d for d, _ in instances])  # (N, K, 3)
        scales = np.stack([s for _, s in instances])
        if cfg.merge_fragments and len(data) > 1:
            data, scales = merge_fragments(data, scales, self.skeleton, self.gaps, cfg.max_instances,
                                           cfg.merge_slack)
        return scored_annotations(data, scales, self.skeleton, cfg, grown.extent, keep_all)

    def _check_fields(self, cif: np.ndarray, caf: np.ndarray) -> None:
        k, n_bones = self.skeleton.n_keypoints, len(self.skeleton.bones)
        if cif.shape[0] != k or caf.shape[0] != n_bones:
            raise ValueError(f"fields do not match keypoint model {self.model.name!r}: CIF has {cif.shape[0]} "
                             f"types (expected {k}), CAF has {caf.shape[0]} bones (expected {n_bones})")


def decode(cif: np.ndarray, caf: np.ndarray, model: KeypointModel | str, config: DecoderConfig = DecoderConfig(),
           stride: int = 8) -> list[Annotation]:
    """Decode one image's fields (see CompositeFieldDecoder)."""
    return CompositeFieldDecoder(model, stride, config).decode(cif, caf)
