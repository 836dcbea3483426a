"""Depth lifting: 2D keypoints, a depth map and intrinsics to camera-frame 3D joints (mm), each with a status.

Per keypoint, vectorised over all the keypoints of an image:

1. read: a robust depth (`LiftConfig.statistic`) of the valid pixels in a square window around
   the keypoint, its half-side `window` x the keypoint's scale (2·sigma·sqrt(area), px);
2. fill: a window without a valid pixel takes the mean of the k = 3 nearest valid pixels of the
   map (`scipy.spatial.cKDTree`, seed 002's rule), unless they lie beyond `max_fill_px`;
3. surface correction: the camera sees the skin, in front of the joint by the finger's or limb's
   radius: where the depth around a measured joint allows, a sphere fitted on the joint's ray gives
   its depth and radius (`depth.surface_fit`); elsewhere the keypoint model's `surface_offset_mm`
   is added to the depth read, scaled by the ratio of fitted to assumed radii of its part;
4. back-projection through the intrinsics (undistorted);
5. skeleton check: a bone (or a chain of bones through joints without a reading) whose lifted 3D
   length exceeds its model length (`bone_length_mm`, summed) x (1 + `bone_tolerance`) +
   `bone_margin_mm` is broken; the joint breaking most bones (ties:
   the one farthest in depth from its neighbours) loses its reading, repeatedly, until no bone
   is broken. A joint read in front of where its neighbours put it is *occluded* (something
   covers it), one read behind *breaks_bone*; then groups of a size no hand has are *off_surface*;
6. covered joints: a joint the 2D source marks as covered (`hidden`, e.g. COCO visibility 1) is
   not read; with a `prior` (a shape from the learned lifter, pifhands.lifter.results.depth_prior)
   the prior's relative depths are placed at the median offset of the accepted readings, and an
   accepted joint read more than `prior_front_mm` in front of its place there is *occluded*
   (it reads what covers it: a finger behind its own palm breaks no bone);
7. the accepted joints are placed at the depth step 3 gives (the fitted sphere's centre where there
   is one; the checks above judge the readings plus the model's offsets); joints without an
   accepted reading take the placed prior's depth where there is one (`prior_fill`), else the mean
   depth of their accepted neighbours along the bones (spreading through the tree), so they keep a
   3D position when the skeleton gives one.

Joints missing in 2D are unknowns: the checks judge each reading by the joints that are there, along
the chain of bones through the missing ones (at most as long as its bones together), never by the
size of what is left; a joint with no bone to another reading is judged by its own surface too.

Statuses (`STATUSES`): measured (window read, accepted), filled (k-nearest fill, accepted); a reading
dropped says why: occluded (something covers it), breaks_bone (breaks a bone or chain to a trusted
joint, or its group cannot join the rest), off_surface (read on another surface: its group's size, or
behind the front of its own window), no_depth (no reading); missing (no 2D position: its 3D position is
NaN). `rejected` is the one word of files written before the reasons (`DROPPED` holds them all).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np

from pifhands.depth.camera import Intrinsics, back_project
from pifhands.depth.config import LiftConfig
from pifhands.depth.surface_fit import fit_spheres, radius_scales
from pifhands.skeletons import KeypointModel

STATUSES = ("missing", "measured", "filled", "rejected", "occluded", "breaks_bone", "off_surface", "no_depth")
MISSING, MEASURED, FILLED, REJECTED, OCCLUDED, BREAKS_BONE, OFF_SURFACE, NO_DEPTH = range(len(STATUSES))
#: the statuses of joints whose own reading was kept
ACCEPTED = (MEASURED, FILLED)
#: the statuses of joints with a 2D position whose reading was not kept, each saying why (`rejected`: the
#: one word files written before the reasons existed use for the last three)
DROPPED = (OCCLUDED, BREAKS_BONE, OFF_SURFACE, NO_DEPTH, REJECTED)
#: keypoints read per gather (memory: this x (2 max_window_px + 1)^2 values)
_CHUNK = 2048


@dataclass
class LiftResult:
    """The lift of N instances of one keypoint model.

    `points` (N, K, 3) mm in the camera frame (NaN: unknown); `status` (N, K) int codes into
    STATUSES; `surface_mm` (N, K) the depth read or filled at each keypoint before correction
    (NaN: none); `window_px` (N, K) the half-side of the window read; `radius_mm` (N, K) the
    surface-to-joint distance used (a fitted sphere's radius, else the scaled model offset; NaN: none).
    """

    points: np.ndarray
    status: np.ndarray
    surface_mm: np.ndarray
    window_px: np.ndarray
    radius_mm: np.ndarray | None = None

    def status_names(self) -> list[list[str]]:
        return [[STATUSES[s] for s in row] for row in self.status.tolist()]


class ValidPixels:
    """The valid pixels of one depth map, with a k-d tree over them built on first use."""

    def __init__(self, depth_mm: np.ndarray) -> None:
        self.depth = depth_mm
        self._tree = None
        self._values: np.ndarray | None = None

    def nearest_mean(self, xy: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean depth of the k valid pixels nearest to each (x, y), and the distance (px) of the farthest of them."""
        if self._tree is None:
            from scipy.spatial import cKDTree
            rows, cols = np.nonzero(np.isfinite(self.depth))
            self._values = self.depth[rows, cols]
            self._tree = cKDTree(np.stack([cols, rows], axis=1).astype(np.float64)) if len(rows) else False
        n = len(xy)
        if self._tree is False or len(self._values) < k:
            return np.full(n, np.nan), np.full(n, np.inf)
        dist, idx = self._tree.query(xy, k=k)
        dist, idx = dist.reshape(n, k), idx.reshape(n, k)
        return self._values[idx].mean(axis=1), dist.max(axis=1)


def keypoint_scales(model: KeypointModel, xy: np.ndarray, has2d: np.ndarray,
                    areas: np.ndarray | None = None) -> np.ndarray:
    """(N, K) keypoint scales in px: 2·sigma_k·sqrt(area), the area given or that of the 2D keypoint box."""
    if areas is None:
        lo = np.where(has2d[..., None], xy, np.inf).min(axis=1)
        hi = np.where(has2d[..., None], xy, -np.inf).max(axis=1)
        side = np.where(np.isfinite(hi - lo), np.maximum(hi - lo, 1.0), 1.0)
        areas = side[:, 0] * side[:, 1]
    areas = np.maximum(np.asarray(areas, dtype=np.float64).reshape(-1), 1.0)
    return 2.0 * model.sigmas_array()[None, :] * np.sqrt(areas)[:, None]


def window_depths(depth_mm: np.ndarray, xy: np.ndarray, half: np.ndarray, statistic: str = "median",
                  near_band_mm: float = 15.0) -> np.ndarray:
    """(M,) robust depth of the valid pixels within the square of half-side `half` (px) around each
    (x, y) (nearest pixel centre); NaN where the window holds none or lies outside the map."""
    h, w = depth_mm.shape
    out = np.full(len(xy), np.nan)
    if len(xy) == 0:
        return out
    r = int(half.max())
    off = np.arange(-r, r + 1)
    dy, dx = np.meshgrid(off, off, indexing="ij")
    dx, dy = dx.reshape(-1), dy.reshape(-1)
    for s in range(0, len(xy), _CHUNK):
        c = np.round(xy[s:s + _CHUNK]).astype(np.int64)
        hh = half[s:s + _CHUNK, None]
        px, py = c[:, :1] + dx[None], c[:, 1:] + dy[None]
        keep = (np.abs(dx)[None] <= hh) & (np.abs(dy)[None] <= hh) & (px >= 0) & (px < w) & (py >= 0) & (py < h)
        vals = np.where(keep, depth_mm[np.clip(py, 0, h - 1), np.clip(px, 0, w - 1)], np.nan)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows give NaN
            if statistic == "near":
                front = np.nanpercentile(vals, 10, axis=1)
                vals = np.where(vals <= front[:, None] + near_band_mm, vals, np.nan)
            out[s:s + _CHUNK] = np.nanmedian(vals, axis=1)
    return out


def read_keypoint_depths(pixels: ValidPixels, xy: np.ndarray, half: np.ndarray,
                         config: LiftConfig) -> tuple[np.ndarray, np.ndarray]:
    """(M,) surface depth of each keypoint and how it was got (MEASURED, FILLED or MISSING: no reading)."""
    h, w = pixels.depth.shape
    z = window_depths(pixels.depth, xy, half, config.statistic, config.near_band_mm)
    kind = np.where(np.isfinite(z), MEASURED, MISSING)
    inside = (xy[:, 0] >= -0.5) & (xy[:, 0] < w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] < h - 0.5)
    empty = ~np.isfinite(z) & inside
    if empty.any():
        fill, far = pixels.nearest_mean(xy[empty], config.k)
        ok = far <= config.max_fill_px
        z[np.flatnonzero(empty)[ok]] = fill[ok]
        kind[np.flatnonzero(empty)[ok]] = FILLED
    return z, kind


def _neighbour_mean(z: np.ndarray, known: np.ndarray, adjacency: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of the known neighbours' z per joint (N, K), and their count."""
    zk = np.where(known, z, 0.0)
    count = known.astype(np.float64) @ adjacency
    with np.errstate(invalid="ignore", divide="ignore"):
        return (zk @ adjacency) / count, count


@dataclass(frozen=True)
class SkeletonPaths:
    """The keypoint model's skeleton as paths between every pair of joints: `length_mm` (K, K) the model
    length along the bones from one joint to the other (inf: not connected, 0 on the diagonal); `inner`
    (K, K, K) bool: the joints strictly inside that path; `bone` (K, K) bool: the pair is one bone."""

    length_mm: np.ndarray
    inner: np.ndarray
    bone: np.ndarray


_PATHS: dict[tuple, SkeletonPaths] = {}


def skeleton_paths(model: KeypointModel) -> SkeletonPaths:
    """`SkeletonPaths` of a model with bones and bone lengths (the shortest path where the bones form cycles)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import shortest_path

    key = (model.n_keypoints, tuple(map(tuple, model.bones)), tuple(model.bone_length_mm))
    if key in _PATHS:
        return _PATHS[key]
    k = model.n_keypoints
    bones = np.asarray(model.bones, dtype=np.int64).reshape(-1, 2)
    mm = np.maximum(np.asarray(model.bone_length_mm, dtype=np.float64), 1e-6)
    graph = coo_matrix((mm, (bones[:, 0], bones[:, 1])), shape=(k, k)).tocsr()
    length, pred = shortest_path(graph, directed=False, return_predecessors=True)
    inner = np.zeros((k, k, k), bool)
    for i in range(k):
        for j in range(k):
            m = pred[i, j]
            while m >= 0 and m != i:
                inner[i, j, m] = True
                m = pred[i, m]
    bone = np.zeros((k, k), bool)
    bone[bones[:, 0], bones[:, 1]] = bone[bones[:, 1], bones[:, 0]] = True
    _PATHS[key] = SkeletonPaths(length_mm=length, inner=inner, bone=bone)
    return _PATHS[key]


def chain_edges(present: np.ndarray, paths: SkeletonPaths) -> np.ndarray:
    """(N, K, K) bool, symmetric: pairs of `present` joints whose path along the bones passes through no
    other present joint (a bone, or a chain of bones through joints that are not there)."""
    n, k = present.shape
    p = present.astype(np.float64)
    blocked = np.einsum("nm,ijm->nij", p, paths.inner.astype(np.float64)) > 0
    off_diagonal = ~np.eye(k, dtype=bool) & np.isfinite(paths.length_mm)
    return present[:, :, None] & present[:, None, :] & ~blocked & off_diagonal[None]


def chain_limits(paths: SkeletonPaths, config: LiftConfig) -> np.ndarray:
    """(K, K) the longest 3D distance two joints may lie apart: their path's model length x (1 + tolerance)
    + margin (a chain of bones is at most as long as its bones together)."""
    return paths.length_mm * (1.0 + config.bone_tolerance) + config.bone_margin_mm


def check_skeleton(points: np.ndarray, accepted: np.ndarray, model: KeypointModel,
                   config: LiftConfig, support: np.ndarray | None = None,
                   weak: np.ndarray | None = None) -> np.ndarray:
    """(N, K) bool: joints whose reading breaks bones of the skeleton (see the module doc, step 5).

    The bones judged join the joints of `support` (default `accepted`: the joints with a reading) that
    are next to each other along the skeleton: a bone, or a chain of bones through joints without a
    reading (missing in 2D, no depth), whose 3D length may be at most the chain's model length x
    (1 + tolerance) + margin. A joint missing is no evidence: its two neighbours are judged by the
    chain between them."""
    n, k = accepted.shape
    out = np.zeros((n, k), bool)
    if not model.bone_length_mm or not model.bones:
        return out
    paths = skeleton_paths(model)
    edges = chain_edges(accepted if support is None else support | accepted, paths)
    edges &= accepted[:, :, None] & accepted[:, None, :]
    limit = chain_limits(paths, config)
    ok = accepted.copy()
    rows = np.arange(n)
    length = np.linalg.norm(points[:, :, None] - points[:, None, :], axis=3)
    too_long = edges & (np.nan_to_num(length, nan=0.0) > limit[None])
    z = np.nan_to_num(points[..., 2], nan=0.0)
    for _ in range(k):
        live = ok[:, :, None] & ok[:, None, :]
        broken = too_long & live
        if not broken.any():
            break
        count = broken.sum(axis=2).astype(np.float64)
        adj = (edges & live).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            ref = np.einsum("nij,nj->ni", adj, z) / adj.sum(axis=2)
        deviation = np.nan_to_num(np.abs(z - ref), nan=0.0)
        # most broken bones first, then the largest depth deviation from the neighbours
        if weak is not None:  # then a reading filled from the nearest pixels before one read in its window
            deviation = deviation + 1e6 * weak
        key = np.where(count > 0, count * 1e9 + deviation, -1.0)
        worst = key.argmax(axis=1)
        hit = broken.any(axis=(1, 2))
        out[rows[hit], worst[hit]] = True
        ok[rows[hit], worst[hit]] = False
    return out


def bound_by_bones(present: np.ndarray, model: KeypointModel) -> np.ndarray:
    """(N, K) bool: joints with a bone to another `present` joint."""
    k = present.shape[1]
    bones = np.asarray(model.bones, dtype=np.int64).reshape(-1, 2)
    adjacency = np.zeros((k, k), np.int64)
    adjacency[bones[:, 0], bones[:, 1]] = adjacency[bones[:, 1], bones[:, 0]] = 1
    return (present.astype(np.int64) @ adjacency) > 0


def loose_behind_surface(depth_mm: np.ndarray, xy: np.ndarray, half: np.ndarray, surface: np.ndarray,
                         accepted: np.ndarray, kind: np.ndarray, model: KeypointModel,
                         config: LiftConfig) -> np.ndarray:
    """(N, K) bool: accepted joints without a bone to another joint with a reading whose window reads
    behind a nearer surface it also holds (its median more than `surface_jump_mm` + 2 x the joint's offset
    behind the window's front, `near` statistic): the background seen past a finger or a flying pixel,
    which only a bone could otherwise catch (a chain through missing joints allows far more)."""
    n, k = accepted.shape
    if config.surface_jump_mm <= 0 or not model.bones:
        return np.zeros((n, k), bool)
    todo = accepted & ~bound_by_bones(accepted, model) & (kind == MEASURED)
    out = np.zeros((n, k), bool)
    if not todo.any():
        return out
    offset = np.asarray(model.surface_offset_mm, dtype=np.float64) if model.surface_offset_mm else np.zeros(k)
    front = window_depths(depth_mm, xy[todo], np.maximum(half[todo], 1), "near", config.near_band_mm)
    gap = config.surface_jump_mm + 2.0 * np.broadcast_to(offset, (n, k))[todo]
    out[todo] = np.nan_to_num(surface[todo] - front, nan=0.0) > gap
    return out


def judge_islands(points: np.ndarray, xy: np.ndarray, accepted: np.ndarray, model: KeypointModel,
                  intr: Intrinsics, config: LiftConfig,
                  support: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) bool twice: accepted joints whose island of accepted joints has an implausible size (read on
    another surface: an occluder, the background), and those of islands cut off from their skeleton's main
    part whose depth breaks a bone (or chain) to it.

    Islands are the groups of accepted joints joined by bones or by chains of bones through joints
    without a reading (`support`: the joints with a reading, default `accepted`; a joint whose reading was
    rejected separates its two sides). An island whose lifted bones (both ends in it, `min_scale_mm` of
    model length or more) add up to less than 1 / (1 + tolerance) or more than (1 + tolerance) times the
    model's is rejected whole: read at an occluder's depth a hand comes out too small, at the
    background's too large (and when nothing left is large enough to show its size, the rest goes with
    it). An island too small to show its size is never rejected for that alone. Per instance, the largest
    remaining island is the anchor; each other island (largest first) joins it when every bone from it to
    a joint whose depth the anchor implies (spread along the bones) is unbroken and no pair of its joints
    and the anchor's lies farther apart than their chain allows, else all its joints are rejected.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, k = accepted.shape
    wrong = np.zeros((n, k), bool)
    detached = np.zeros((n, k), bool)
    if not model.bone_length_mm or not model.bones:
        return wrong, detached
    a, b, limit = _bone_arrays(model, config)
    paths = skeleton_paths(model)
    support = accepted if support is None else support
    edges = chain_edges(support, paths) & accepted[:, :, None] & accepted[:, None, :]
    chain_limit = chain_limits(paths, config)
    bone_mm = np.asarray(model.bone_length_mm, dtype=np.float64)
    for i in np.flatnonzero(accepted.any(axis=1)):
        ok = accepted[i]
        # an island's size: its lifted bones against the model's, over the groups joined by bones (a chain
        # through missing joints may be bent, so it shows no size); read at an occluder's (or the
        # background's) depth, a whole hand comes out too small (too large)
        inner = ok[a] & ok[b]
        graph = coo_matrix((np.ones(int(inner.sum())), (a[inner], b[inner])), shape=(k, k))
        _, labels = connected_components(graph, directed=False)
        length = np.linalg.norm(points[i, a] - points[i, b], axis=1)
        plausible, judged, wrong_size = [], False, False
        for c in np.unique(labels[ok]):
            group = np.flatnonzero(ok & (labels == c))
            inside = np.isin(a, group) & np.isin(b, group)
            model_mm = float(np.sum(bone_mm[inside]))
            ratio = _size_ratio(length[inside], bone_mm[inside])
            if model_mm >= config.min_scale_mm and not (
                    1.0 / (1.0 + config.bone_tolerance) <= ratio <= 1.0 + config.bone_tolerance):
                wrong[i, group] = True
                wrong_size = True
            else:
                plausible.append(group)
                judged |= model_mm >= config.min_scale_mm
        rest = np.concatenate(plausible) if plausible else np.zeros(0, np.int64)
        if wrong_size and not judged and wrong[i].sum() >= len(rest):
            # most of the hand was read on another surface and what is left is too small to show its
            # size: no anchor to trust (a few joints next to a wrong-sized part are no evidence of that)
            wrong[i, rest] = True
            continue
        keep = ok & ~wrong[i]
        _, labels = connected_components(edges[i] & keep[:, None] & keep[None], directed=False)
        plausible = [np.flatnonzero(keep & (labels == c)) for c in np.unique(labels[keep])]
        islands = plausible
        if len(islands) < 2:
            continue
        islands.sort(key=len, reverse=True)
        anchor = np.zeros(k, bool)
        anchor[islands[0]] = True
        for island in islands[1:]:
            member = np.zeros(k, bool)
            member[island] = True
            z, known = infer_from_neighbours(np.where(anchor, points[i, :, 2], np.nan)[None], anchor[None],
                                             ~anchor[None] & ~member[None], model)
            known = known[0] & np.isfinite(xy[i, :, 0])
            z = z[0]
            guess = np.full((k, 3), np.nan)
            guess[known] = back_project(xy[i, known], z[known], intr)
            guess[anchor] = points[i, anchor]
            cross = (member[a] & known[b] & ~member[b]) | (member[b] & known[a] & ~member[a])
            ends_in = np.where(member[a[cross]], a[cross], b[cross])
            ends_out = np.where(member[a[cross]], b[cross], a[cross])
            bones_broken = (np.linalg.norm(points[i, ends_in] - guess[ends_out], axis=1) > limit[cross]).any()
            gap = np.linalg.norm(points[i, member][:, None] - points[i, anchor][None], axis=2)
            chains_broken = (gap > chain_limit[np.ix_(member, anchor)]).any()
            if bones_broken or chains_broken:
                detached[i, island] = True
            else:
                anchor |= member
    return wrong, detached


def _size_ratio(lifted_mm: np.ndarray, model_mm: np.ndarray, small: int = 4) -> float:
    """A group's size against the model's: its lifted bones' total length over their model lengths; for a
    group of at most `small` bones the median of their ratios, so that one noisy bone does not hide its
    size (over a whole hand the total, which a hand's own proportions move less)."""
    if model_mm.sum() <= 0:
        return 1.0
    if len(model_mm) <= small:
        return float(np.median(lifted_mm / model_mm))
    return float(lifted_mm.sum() / model_mm.sum())


def _bone_arrays(model: KeypointModel, config: LiftConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    bones = np.asarray(model.bones, dtype=np.int64).reshape(-1, 2)
    limit = np.asarray(model.bone_length_mm) * (1.0 + config.bone_tolerance) + config.bone_margin_mm
    return bones[:, 0], bones[:, 1], limit


def infer_from_neighbours(z: np.ndarray, known: np.ndarray, want: np.ndarray,
                          model: KeypointModel) -> tuple[np.ndarray, np.ndarray]:
    """Depths for the `want` joints without a known depth: the mean of known neighbours, spread along the bones."""
    n, k = z.shape
    z, known = z.copy(), known.copy()
    if not model.bones:
        return z, known
    bones = np.asarray(model.bones, dtype=np.int64)
    adjacency = np.zeros((k, k))
    adjacency[bones[:, 0], bones[:, 1]] = adjacency[bones[:, 1], bones[:, 0]] = 1.0
    for _ in range(k):
        mean, count = _neighbour_mean(z, known, adjacency)
        new = want & ~known & (count > 0)
        if not new.any():
            break
        z[new] = mean[new]
        known |= new
    return z, known


@dataclass(frozen=True)
class PriorShape:
    """Relative 3D shapes of N instances from another source (the learned lifter).

    `points` (C, N, K, 3) mm, NaN unknown: C candidate shapes per instance (a side-less hand's two
    handednesses, say), of which each group takes the one its accepted readings fit best; `group`
    (K,) int: joints of one group share an origin (a hand's palm), -1 none.
    """

    points: np.ndarray
    group: np.ndarray


#: what judges depth readings against a shape: (keypoint model, (N, K, 3) keypoints) -> a PriorShape or None
PriorFn = Callable[[KeypointModel, np.ndarray], "PriorShape | None"]


def place_prior(z: np.ndarray, prior: PriorShape, accepted: np.ndarray, min_joints: int) -> np.ndarray:
    """(N, K) the prior's relative depths, each group moved to the median offset of its accepted readings.

    Of several candidate shapes a group takes the one with the smallest median absolute residual
    there. NaN where the prior has no value, or where fewer than `min_joints` of the group's
    accepted joints have one to place it by.
    """
    n, k = z.shape
    cand = np.asarray(prior.points, dtype=np.float64).reshape(-1, n, k, 3)[..., 2]
    group = np.asarray(prior.group, dtype=np.int64).reshape(k)
    placed = np.full((n, k), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # groups without a usable joint give NaN
        for g in np.unique(group[group >= 0]):
            cols = group == g
            pz, zz, ok = cand[:, :, cols], z[None, :, cols], accepted[None, :, cols]
            usable = ok & np.isfinite(pz) & np.isfinite(zz)
            offset = np.nanmedian(np.where(usable, zz - pz, np.nan), axis=2)  # (C, N)
            misfit = np.nanmedian(np.where(usable, np.abs(zz - pz - offset[..., None]), np.nan), axis=2)
            misfit = np.where(usable.sum(axis=2) >= max(min_joints, 1), misfit, np.inf)
            best = np.argmin(misfit, axis=0)  # (N,)
            rows = np.arange(n)
            fits = np.isfinite(misfit[best, rows])
            placed[np.ix_(fits, cols)] = offset[best, rows][fits, None] + pz[best, rows][fits]
    return placed


def lift_keypoints(keypoints: np.ndarray, depth_mm: np.ndarray, intr: Intrinsics, model: KeypointModel,
                   config: LiftConfig = LiftConfig(), areas: np.ndarray | None = None,
                   pixels: ValidPixels | None = None, hidden: np.ndarray | None = None,
                   prior: PriorShape | None = None) -> LiftResult:
    """Lift (N, K, 3) keypoints (x, y, confidence or visibility) of one image to 3D with a status each.

    `areas` (N,) instance areas for the keypoint scales (default: the 2D keypoint boxes);
    `pixels` a `ValidPixels` of this depth map to share its k-d tree between calls;
    `hidden` (N, K) bool: joints the 2D source says something covers (status occluded, never read);
    `prior` a relative 3D shape per instance (`PriorShape`), of which the depths judge and fill the
    readings (steps 6 and 7 of the module doc).
    """
    kps = np.asarray(keypoints, dtype=np.float64).reshape(-1, model.n_keypoints, 3)
    n, k = kps.shape[:2]
    xy = kps[..., :2]
    has2d = np.isfinite(xy).all(axis=2) & (np.nan_to_num(kps[..., 2], nan=0.0) > config.min_confidence)
    scales = keypoint_scales(model, xy, has2d, areas)
    half = np.clip(np.round(config.window * scales), config.min_window_px, config.max_window_px).astype(np.int64)
    surface = np.full((n, k), np.nan)
    kind = np.full((n, k), MISSING)
    if has2d.any() and config.radius_cap > 0 and model.surface_offset_mm:
        # a first read in a small window gives the depth at which each joint's radius is seen
        small = np.minimum(half[has2d], max(config.min_window_px, 2))
        first = window_depths(depth_mm, xy[has2d], small, config.statistic, config.near_band_mm)
        radius_px = config.radius_cap * np.asarray(model.surface_offset_mm)[None].repeat(n, 0)[has2d] * intr.fx / first
        cap = np.where(np.isfinite(radius_px), np.floor(radius_px), config.max_window_px)
        half[has2d] = np.clip(np.minimum(half[has2d], cap), config.min_window_px, config.max_window_px)
    if has2d.any():
        pixels = ValidPixels(depth_mm) if pixels is None else pixels
        z, how = read_keypoint_depths(pixels, xy[has2d], half[has2d], config)
        surface[has2d], kind[has2d] = z, how
    offset = np.asarray(model.surface_offset_mm, dtype=np.float64) if (
        config.surface_correction and model.surface_offset_mm) else np.zeros(k)
    # the checks below judge the readings with the model's offsets; the accepted joints are then placed
    # at the depths the surface's shape gives (checking the fitted depths instead flagged 0.7-1.6 points
    # fewer of the occluded hand joints on the benchmark, with the same accepted error)
    z = surface + offset[None]
    z_joint, radius = surface_depths(depth_mm, intr, xy, surface, kind == MEASURED, offset, model, config)
    reading = np.isfinite(z)
    points = np.full((n, k, 3), np.nan)
    if reading.any():
        points[reading] = back_project(xy[reading], z[reading], intr)
    broken = check_skeleton(points, reading, model, config, weak=kind == FILLED)
    behind = loose_behind_surface(depth_mm, xy, half, surface, reading & ~broken, kind, model, config)
    broken |= behind
    if config.loose_fill_dropped:
        # a fill (the nearest valid pixels, up to max_fill_px away) with no bone to check it by: no reading
        loose_fill = reading & ~broken & (kind == FILLED) & ~bound_by_bones(reading & ~broken, model)
        reading = reading & ~loose_fill
        points[loose_fill] = np.nan
    xy_given = np.where(has2d[..., None], xy, np.nan)  # a joint missing in 2D has no position to guess at
    wrong_size, detached = judge_islands(points, xy_given, reading & ~broken, model, intr, config, support=reading)
    off_surface = (wrong_size & ~broken) | behind
    broken |= wrong_size | detached
    # covered joints stay in the checks above: taking their (occluder's) readings out of them left the
    # depth-visible accepted hand joints at 8.2 mm instead of 3.9 on the benchmark (docs/3d.md)
    covered = np.zeros((n, k), bool) if hidden is None else has2d & np.asarray(hidden, bool).reshape(n, k)
    accepted = reading & ~broken & ~covered
    placed = None
    if prior is not None:
        placed = place_prior(z, prior, accepted, config.prior_min_joints)
        behind_cover = accepted & np.isfinite(placed) & (z < placed - config.prior_front_mm)
        covered |= behind_cover
        accepted &= ~behind_cover
    # the depths of the joints without an accepted reading spread along the bones, through the joints
    # missing in 2D too (they carry no position of their own, only the chain)
    z_inf, known = infer_from_neighbours(np.where(accepted, z, np.nan), accepted, ~accepted, model)
    known &= has2d
    if placed is not None and config.prior_fill:
        use = has2d & ~accepted & np.isfinite(placed)
        z_inf, known = np.where(use, placed, z_inf), known | use
    status = np.where(accepted, kind, MISSING)
    unread = has2d & ~accepted
    status = np.where(unread & broken, BREAKS_BONE, status)
    status = np.where(unread & off_surface, OFF_SURFACE, status)
    status = np.where(has2d & ~reading, NO_DEPTH, status)
    # a reading in front of where the skeleton (or the prior) puts the joint: something covers it
    in_front = (broken & np.isfinite(z_inf) & (z < z_inf)) | covered
    status = np.where(in_front, OCCLUDED, status)
    fill = unread & known
    if fill.any():
        points[fill] = back_project(xy[fill], z_inf[fill], intr)
    if accepted.any():
        points[accepted] = back_project(xy[accepted], z_joint[accepted], intr)
    points[unread & ~known] = np.nan
    points[~has2d] = np.nan
    return LiftResult(points=points, status=status.astype(np.int64), surface_mm=surface, window_px=half,
                      radius_mm=radius)


def surface_depths(depth_mm: np.ndarray, intr: Intrinsics, xy: np.ndarray, surface: np.ndarray,
                   measured: np.ndarray, offset: np.ndarray, model: KeypointModel,
                   config: LiftConfig) -> tuple[np.ndarray, np.ndarray]:
    """(N, K) joint depths from the surface read (step 3): a sphere fitted on the joint's ray where the
    depth around a measured joint allows (`depth.surface_fit`), else the read plus the joint's radius
    (the model's offset, scaled by its part's fitted radii with `radius_scale`); and (N, K) the
    radius used per joint (NaN: none)."""
    n, k = surface.shape
    radius = np.broadcast_to(offset[None], (n, k)).astype(np.float64)
    if not (config.surface_fit and (offset > 0).any() and measured.any()):
        return surface + radius, np.where(np.isfinite(surface) & (radius > 0), radius, np.nan)
    todo = measured & (offset[None] > 0)
    fit = fit_spheres(depth_mm, intr, xy[todo], surface[todo], radius[todo], config)
    fitted = np.zeros((n, k), bool)
    fitted[todo] = fit.accepted
    z_fit = np.full((n, k), np.nan)
    z_fit[todo] = fit.z_mm
    r_fit = np.full((n, k), np.nan)
    r_fit[todo] = fit.radius_mm
    if config.radius_scale:
        radius = radius * radius_scales(r_fit, offset, fitted, model_parts(model))
    z = np.where(fitted, z_fit, surface + radius)
    radius = np.where(fitted, r_fit, radius)
    return z, np.where(np.isfinite(z) & (radius > 0), radius, np.nan)


def model_parts(model: KeypointModel) -> list[np.ndarray]:
    """The model's parts as index arrays, and the joints in none of them as one more."""
    k = model.n_keypoints
    parts = [np.asarray(sorted(set(v)), dtype=np.int64) for v in model.parts.values()]
    rest = np.setdiff1d(np.arange(k), np.concatenate(parts) if parts else np.zeros(0, np.int64))
    return [p for p in parts if len(p)] + ([rest] if len(rest) else [])
