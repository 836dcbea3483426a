"""Steps 1-3 for one image: the vote map, seeds, and instances grown along the bones (`grow`).

Growth is one rule with three implementations (engines): `compiled` runs it as machine code
(Numba), the fastest at every scene size, on skeletons without cycles; `onebyone` grows the
seeds one at a time in plain Python, the one for skeletons with cycles; `waves` grows many at
once, vectorised NumPy, for crowds when Numba is missing or disabled ($PIFHANDS_NO_JIT=1). They
give the same instances (to the last bits of the exponentials). Without Numba, `grow` takes
waves where an image holds more than WAVE_VOTES CIF votes per keypoint type; that choice depends
on the fields and the CIF threshold only, never on the seed threshold, so a decoding at a higher
seed threshold still grows exactly a prefix of the instances grown at a lower one (see `Grown`).
Nothing of an image is kept between calls.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from pifhands.decoder import compiled
from pifhands.decoder.cells import Votes, vote_map
from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.onebyone import cell_lists, grow_one_by_one
from pifhands.decoder.skeleton import SkeletonTables
from pifhands.decoder.waves import grow_in_waves, wave_index

#: one grown instance: (K, 3) keypoints (x, y, confidence) and (K,) scales
Instance = tuple[np.ndarray, np.ndarray]
#: CIF votes per keypoint type above which an image grows in waves (a person leaves about 9 per
#: joint in the 3x3 cells around it, so about two people)
WAVE_VOTES = 20
#: the growth implementations `grow` can be asked for
ENGINES = ("auto", "compiled", "waves", "onebyone")


@dataclass
class Grown:
    """Instances grown from one image's seeds (steps 1-3), before scoring and thresholds.

    Seeds are visited from the strongest down, and a seed's growth depends only on the instances
    grown before it. Where the visiting order is by seed score alone (`monotone`; true when all
    score weights are equal), a decoding at a higher seed threshold visits exactly a prefix of
    these seeds and grows the same instances: `prefix(t)` of them. `timing` holds the
    milliseconds spent preparing the lookups (`prepare_ms`) and growing (`grow_ms`).
    """

    instances: list[Instance]
    seed_scores: list[float]
    seed_threshold: float
    monotone: bool
    extent: tuple[float, float]
    timing: dict[str, float] = field(default_factory=dict)

    def prefix(self, seed_threshold: float) -> int:
        """How many instances a decoding at `seed_threshold` grows (same other settings)."""
        if seed_threshold < self.seed_threshold:
            raise ValueError(f"instances grown at seed threshold {self.seed_threshold:g} cannot give "
                             f"those of the lower threshold {seed_threshold:g}")
        if not self.monotone:
            raise ValueError("seeds were not visited in score order (unequal score weights); decode "
                             "at each seed threshold instead")
        n = 0
        for score in self.seed_scores:
            if not score > seed_threshold:
                break
            n += 1
        return n


@dataclass(frozen=True, slots=True)
class Seeds:
    """Seeds in visiting order: vote map score, keypoint type, position, CIF scale there."""

    score: np.ndarray  # (S,) float64
    t: np.ndarray      # (S,) int64
    x: np.ndarray      # (S,) float64
    y: np.ndarray      # (S,) float64
    scale: np.ndarray  # (S,) float64


def seeds(hr: np.ndarray, cell: float, votes: Votes, cif: np.ndarray, stride: int, seed_threshold: float,
          weights: np.ndarray, min_sigma: float) -> Seeds:
    """Step 2: votes whose map value exceeds `seed_threshold`, one per type and map cell, strongest first."""
    k, hh, hw = hr.shape
    types, x, y = votes.t.astype(np.int64), votes.x, votes.y
    ix = np.clip(np.round(x / cell), 0, hw - 1).astype(np.int64)
    iy = np.clip(np.round(y / cell), 0, hh - 1).astype(np.int64)
    score = np.minimum(hr[types, iy, ix], 1.0)
    keep = score > seed_threshold
    types, x, y, score, ix, iy = types[keep], x[keep], y[keep], score[keep], ix[keep], iy[keep]
    # one seed per (type, high-resolution cell): the strongest
    key = (types * hh + iy) * hw + ix
    order = np.lexsort((-score, key))
    _, first = np.unique(key[order], return_index=True)
    sel = order[first]
    rank = score[sel] * weights[types[sel]]
    sel = sel[np.argsort(-rank, kind="stable")]
    t, x, y = types[sel], x[sel], y[sel]
    return Seeds(score[sel], t, x, y, seed_scales(cif, t, x, y, stride, min_sigma))


def seed_scales(cif: np.ndarray, t: np.ndarray, x: np.ndarray, y: np.ndarray, stride: int,
                min_sigma: float) -> np.ndarray:
    """The CIF scale of type t at the field cell nearest to each (x, y), at least `min_sigma`."""
    gh, gw = cif.shape[2:]
    j = np.clip(np.rint(x / stride), 0, gw - 1).astype(np.int64)
    i = np.clip(np.rint(y / stride), 0, gh - 1).astype(np.int64)
    return np.maximum(cif[t, 4, i, j].astype(np.float64), min_sigma)


def in_waves(skeleton: SkeletonTables, votes: Votes) -> bool:
    """Whether NumPy growth (no Numba) takes waves for this image (see the module's docstring)."""
    return skeleton.is_forest and len(votes.t) > WAVE_VOTES * skeleton.n_keypoints


def engine_for(skeleton: SkeletonTables, votes: Votes, engine: str = "auto") -> str:
    """The implementation `grow` uses: `engine`, or for "auto" compiled where it can run, else waves or one by one."""
    if engine not in ENGINES:
        raise ValueError(f"unknown growth engine {engine!r}; choose one of {', '.join(ENGINES)}")
    if engine in ("compiled", "waves") and not skeleton.is_forest:
        raise ValueError(f"keypoint model {skeleton.name!r} has cycles: it cannot grow {engine!r} (only one by one)")
    if engine != "auto":
        return engine
    if skeleton.is_forest and compiled.available():
        return "compiled"
    return "waves" if in_waves(skeleton, votes) else "onebyone"


def grow(cif: np.ndarray, caf: np.ndarray, stride: int, skeleton: SkeletonTables, config: DecoderConfig,
         engine: str = "auto") -> Grown:
    """Steps 1-3: every instance grown from the seeds above `config.seed_threshold`, in seed order.

    `engine` forces one implementation (see `ENGINES` and `engine_for`).
    """
    t0 = time.perf_counter()
    hr, cell, votes = vote_map(cif, stride, config)
    found = seeds(hr, cell, votes, cif, stride, config.seed_threshold, skeleton.weights, config.min_sigma)
    engine = engine_for(skeleton, votes, engine)
    args = (found.score, found.t, found.x, found.y, found.scale)
    cap = 4 * config.max_instances
    if engine in ("compiled", "waves"):
        index = wave_index(hr, cell, votes, caf, stride, config)
        t1 = time.perf_counter()
        grow_with = compiled.grow_compiled if engine == "compiled" else grow_in_waves
        instances, seed_scores = grow_with(*args, index, skeleton, config, cap)
    else:
        lists = cell_lists(hr, cell, votes, caf, stride, config)
        t1 = time.perf_counter()
        instances, seed_scores = grow_one_by_one(*args, lists, skeleton, config, cap)
    monotone = bool(np.all(found.score[1:] <= found.score[:-1]))
    gh, gw = cif.shape[2:]
    extent = ((gw - 1) * stride, (gh - 1) * stride)
    timing = {"prepare_ms": (t1 - t0) * 1e3, "grow_ms": (time.perf_counter() - t1) * 1e3}
    return Grown(instances, seed_scores, config.seed_threshold, monotone, extent, timing)
