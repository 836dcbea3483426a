"""CIF and CAF target encoders: annotations of one image to field targets with three cell states.

Positive cells hold 1, negative cells 0, ignored cells NaN (see `fields.meta` for the layout).
Rules, applied in this order:

1. every cell starts negative (background and padding alike);
2. every cell whose pixel lies in an ignore box or ignore mask is ignored, for all types;
3. types (and bones touching types) that the sample's source does not annotate are ignored everywhere;
4. with `FieldConfig.occluded == "ignore"`, the CIF patch of an occluded keypoint (v = 1) is
   ignored for its type instead of being positive (bones still end at occluded joints);
5. positives are written last and win over rules 2 and 4: a labelled keypoint inside an ignore
   region of an unannotated neighbour stays supervised. A cell claimed by several instances of the same
   type belongs to the nearest keypoint (CIF) or the nearest bone line (CAF).

Bones end at labelled joints and at joints known to be out of frame (`Annotation.outside`).
Joints more than one image side outside the image, or not finite, are taken as not labelled
(`usable_points`): broken data must not cost memory or poison the scales.
"""
from __future__ import annotations

from dataclasses import dataclass, fields as dc_fields, replace
from typing import Sequence

import numpy as np

from pifhands.annotations.regions import ignored_region
from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import KeypointModel, get_model
from pifhands.fields.meta import FieldConfig, field_shape, keypoint_scales


@dataclass
class Targets:
    """Field targets of one image (float32 numpy arrays; NaN = ignored / undefined)."""

    cif_conf: np.ndarray
    cif_xy: np.ndarray
    cif_scale: np.ndarray
    caf_conf: np.ndarray
    caf_xy1: np.ndarray
    caf_xy2: np.ndarray
    caf_scale1: np.ndarray
    caf_scale2: np.ndarray

    def to_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dc_fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, np.ndarray]) -> "Targets":
        return cls(**{f.name: np.asarray(data[f.name]) for f in dc_fields(cls)})


def _cell_ignore_mask(sample: Sample, height: int, width: int, stride: int,
                      grid_shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: cells whose pixel position falls in an ignore box or mask."""
    boxes = np.concatenate([sample.ignore_boxes, sample.unlabelled_boxes])
    return ignored_region(boxes, sample.ignore_mask, grid_shape, stride)


def _nearest_per_cell(keys: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Indices of the entries that are nearest among those sharing a key."""
    order = np.lexsort((dist, keys))
    _, first = np.unique(keys[order], return_index=True)
    return order[first]


def usable_points(xy: np.ndarray, width: int, height: int) -> np.ndarray:
    """(..., ) bool: finite points no farther outside the image than one image side (`xy` (..., 2)).

    Joints beyond that are broken data (1e7 px would cost gigabytes to rasterise along a bone);
    the encoder treats them as not labelled.
    """
    reach = float(max(width, height, 1))
    with np.errstate(invalid="ignore"):
        return (np.isfinite(xy).all(axis=-1) & (xy[..., 0] >= -reach) & (xy[..., 0] <= width + reach)
                & (xy[..., 1] >= -reach) & (xy[..., 1] <= height + reach))


def _instance_arrays(annotations: Sequence[Annotation], model: KeypointModel, min_scale: float,
                     width: int, height: int):
    """Stacked keypoints (N, K, 3), labelled and bone-end masks (N, K), per-keypoint scales (N, K);
    joints that are not `usable_points` are neither labelled nor bone ends, nor count for the scale."""
    k = model.n_keypoints
    if not annotations:
        empty = np.zeros((0, k), dtype=bool)
        return np.zeros((0, k, 3)), empty, empty, np.zeros((0, k))
    kps = np.stack([a.keypoints for a in annotations])
    usable = usable_points(kps[:, :, :2], width, height)
    labelled = np.stack([a.visible for a in annotations]) & usable
    ends = np.stack([a.bone_ends for a in annotations]) & usable
    sized = [a if usable[i].all() or a.area or a.bbox is not None
             else replace(a, keypoints=np.where(usable[i][:, None], a.keypoints, 0.0))
             for i, a in enumerate(annotations)]
    scales = np.stack([keypoint_scales(model, a.scale(), min_scale) for a in sized])
    return kps, labelled, ends, scales


def encode_cif(kps: np.ndarray, labelled: np.ndarray, scales: np.ndarray, grid_shape: tuple[int, int],
               config: FieldConfig, base_conf: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CIF targets; `base_conf` (K, H, W) already holds the negative/ignored states."""
    gh, gw = grid_shape
    n_types = base_conf.shape[0]
    conf = base_conf.copy()
    xy = np.full((n_types, 2, gh, gw), np.nan, dtype=np.float32)
    scale = np.full((n_types, gh, gw), np.nan, dtype=np.float32)
    inst, kp_type = np.nonzero(labelled)
    if len(inst) == 0:
        return conf, xy, scale
    pos = kps[inst, kp_type, :2] / config.stride  # (P, 2) field units
    reach = int(np.ceil(config.cif_radius))
    offsets = np.arange(-reach, reach + 1)
    ox, oy = np.meshgrid(offsets, offsets)
    cells_x = np.round(pos[:, 0])[:, None] + ox.reshape(1, -1)
    cells_y = np.round(pos[:, 1])[:, None] + oy.reshape(1, -1)
    dx = cells_x - pos[:, 0:1]
    dy = cells_y - pos[:, 1:2]
    keep = ((np.abs(dx) <= config.cif_radius) & (np.abs(dy) <= config.cif_radius)
            & (cells_x >= 0) & (cells_x < gw) & (cells_y >= 0) & (cells_y < gh))
    point = np.broadcast_to(np.arange(len(inst))[:, None], keep.shape)[keep]
    cx = cells_x[keep].astype(np.int64)
    cy = cells_y[keep].astype(np.int64)
    d2 = dx[keep] ** 2 + dy[keep] ** 2
    t = kp_type[point]
    winner = _nearest_per_cell((t * gh + cy) * gw + cx, d2)
    point, t, cy, cx = point[winner], t[winner], cy[winner], cx[winner]
    conf[t, cy, cx] = 1.0
    xy[t, 0, cy, cx] = kps[inst[point], t, 0]
    xy[t, 1, cy, cx] = kps[inst[point], t, 1]
    scale[t, cy, cx] = scales[inst[point], t]
    return conf, xy, scale


def encode_caf(kps: np.ndarray, labelled: np.ndarray, scales: np.ndarray, bones: np.ndarray,
               grid_shape: tuple[int, int], config: FieldConfig, base_conf: np.ndarray):
    """CAF targets; `base_conf` (B, H, W) already holds the negative/ignored states."""
    gh, gw = grid_shape
    n_bones = len(bones)
    conf = base_conf.copy()
    xy1 = np.full((n_bones, 2, gh, gw), np.nan, dtype=np.float32)
    xy2 = np.full((n_bones, 2, gh, gw), np.nan, dtype=np.float32)
    s1 = np.full((n_bones, gh, gw), np.nan, dtype=np.float32)
    s2 = np.full((n_bones, gh, gw), np.nan, dtype=np.float32)
    if n_bones == 0 or len(kps) == 0:
        return conf, xy1, xy2, s1, s2
    both = labelled[:, bones[:, 0]] & labelled[:, bones[:, 1]]  # (N, B)
    inst, bone = np.nonzero(both)
    if len(inst) == 0:
        return conf, xy1, xy2, s1, s2
    pa = kps[inst, bones[bone, 0], :2] / config.stride
    pb = kps[inst, bones[bone, 1], :2] / config.stride
    # the stencil covers the middle part of the bone
    ta = pa + config.caf_trim * (pb - pa)
    tb = pb - config.caf_trim * (pb - pa)
    seg = tb - ta
    seg_len = np.linalg.norm(seg, axis=1)
    n_samples = np.maximum(1, np.ceil(seg_len / 0.5).astype(np.int64) + 1)
    seg_id = np.repeat(np.arange(len(inst)), n_samples)
    starts = np.cumsum(n_samples) - n_samples
    frac = (np.arange(len(seg_id)) - starts[seg_id]) / np.maximum(n_samples[seg_id] - 1, 1)
    samples = ta[seg_id] + frac[:, None] * seg[seg_id]
    ox, oy = np.meshgrid(np.arange(-1, 2), np.arange(-1, 2))
    cx = (np.round(samples[:, 0])[:, None] + ox.reshape(1, -1)).reshape(-1).astype(np.int64)
    cy = (np.round(samples[:, 1])[:, None] + oy.reshape(1, -1)).reshape(-1).astype(np.int64)
    sid = np.repeat(seg_id, ox.size)
    inside = (cx >= 0) & (cx < gw) & (cy >= 0) & (cy < gh)
    cx, cy, sid = cx[inside], cy[inside], sid[inside]
    # distance of each candidate cell to its (trimmed) segment
    rel = np.stack([cx, cy], axis=1) - ta[sid]
    denom = np.maximum(seg_len[sid] ** 2, 1e-12)
    u = np.clip((rel * seg[sid]).sum(axis=1) / denom, 0.0, 1.0)
    closest = ta[sid] + u[:, None] * seg[sid]
    d2 = ((np.stack([cx, cy], axis=1) - closest) ** 2).sum(axis=1)
    near = d2 <= config.caf_radius ** 2
    cx, cy, sid, d2 = cx[near], cy[near], sid[near], d2[near]
    b = bone[sid]
    winner = _nearest_per_cell((b * gh + cy) * gw + cx, d2)
    cx, cy, sid, b = cx[winner], cy[winner], sid[winner], b[winner]
    ia, ib = bones[b, 0], bones[b, 1]
    n = inst[sid]
    conf[b, cy, cx] = 1.0
    xy1[b, 0, cy, cx] = kps[n, ia, 0]
    xy1[b, 1, cy, cx] = kps[n, ia, 1]
    xy2[b, 0, cy, cx] = kps[n, ib, 0]
    xy2[b, 1, cy, cx] = kps[n, ib, 1]
    s1[b, cy, cx] = scales[n, ia]
    s2[b, cy, cx] = scales[n, ib]
    return conf, xy1, xy2, s1, s2


def encode_annotations(annotations: Sequence[Annotation], model: KeypointModel | str, width: int, height: int,
                       config: FieldConfig = FieldConfig(), known_types: np.ndarray | None = None,
                       cell_ignored: np.ndarray | None = None) -> Targets:
    """Targets for an image of width x height holding these (already augmented) annotations."""
    km = get_model(model)
    grid = field_shape(width, height, config.stride)
    known = np.ones(km.n_keypoints, dtype=bool) if known_types is None else np.asarray(known_types, dtype=bool)
    bones = np.asarray(km.bones, dtype=np.int64).reshape(-1, 2)
    annotations = [a for a in annotations if not a.iscrowd]
    kps, labelled, ends, scales = _instance_arrays(annotations, km, config.min_scale, width, height)
    labelled &= known[None, :]
    ends &= known[None, :]

    base = np.zeros((1,) + grid, dtype=np.float32)
    if cell_ignored is not None:
        base[0][cell_ignored] = np.nan
    cif_base = np.repeat(base, km.n_keypoints, axis=0)
    cif_base[~known] = np.nan
    caf_base = np.repeat(base, len(bones), axis=0)
    if len(bones):
        caf_base[~(known[bones[:, 0]] & known[bones[:, 1]])] = np.nan

    if config.occluded == "ignore" and len(kps):
        occluded = labelled & (kps[:, :, 2] == 1)
        if occluded.any():
            patch, _, _ = encode_cif(kps, occluded, scales, grid, config, np.zeros_like(cif_base))
            cif_base[patch == 1.0] = np.nan
            labelled = labelled & ~occluded
    cif_conf, cif_xy, cif_scale = encode_cif(kps, labelled, scales, grid, config, cif_base)
    caf = encode_caf(kps, ends, scales, bones, grid, config, caf_base)
    return Targets(cif_conf, cif_xy, cif_scale, *caf)


def encode_sample(sample: Sample, width: int | None = None, height: int | None = None,
                  config: FieldConfig = FieldConfig()) -> Targets:
    """Targets for a sample (ignore boxes, ignore mask and per-type flags honoured)."""
    width = sample.width if width is None else width
    height = sample.height if height is None else height
    grid = field_shape(width, height, config.stride)
    crowd_boxes = [a.box() for a in sample.annotations if a.iscrowd]
    if crowd_boxes:
        sample = Sample(**{**sample.__dict__, "ignore_boxes": np.concatenate([sample.ignore_boxes, crowd_boxes])})
    ignored = _cell_ignore_mask(sample, height, width, config.stride, grid)
    return encode_annotations(sample.annotations, sample.model, width, height, config,
                              known_types=sample.types_known(), cell_ignored=ignored)
