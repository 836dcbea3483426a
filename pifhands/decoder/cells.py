"""Field cells as lookup keys, the two ways rows are filed by them, and step 1: the CIF vote map.

Growth looks up CIF votes and CAF rows by the field cell nearest to a position. A key is
(group, padded cell); the cells of one grid row that lie side by side have consecutive keys.
One-by-one growth files rows in dicts of lists keyed by cell (`index_by_cell`, `cell_key`,
`neighbour_offsets`), the cheapest lookup for one position at a time; growth in waves files
them in a `CellTable` sorted by key, where the rows around a position are a few contiguous
slices and `CellTable.around` finds them for a whole batch of positions at once.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pifhands.decoder.config import DecoderConfig

#: cells of the key grid carry a border of PAD cells, so that a neighbourhood (reach at most
#: PAD) never runs into the next row or group
PAD = 2


def cell_key(group: int, x: float, y: float, stride: int, gh: int, gw: int) -> int:
    """Key of the (padded) field cell nearest to (x, y); positions off the grid go to its border."""
    ci = int(math.floor(y / stride + 0.5))
    cj = int(math.floor(x / stride + 0.5))
    ci = 0 if ci < 0 else (gh - 1 if ci >= gh else ci)
    cj = 0 if cj < 0 else (gw - 1 if cj >= gw else cj)
    return (group * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD


def cell_keys(group: np.ndarray, x: np.ndarray, y: np.ndarray, stride: int, gh: int, gw: int) -> np.ndarray:
    """`cell_key` of many positions at once, as float64 (exact integers)."""
    ci = np.minimum(np.maximum(np.floor(y / stride + 0.5), 0.0), gh - 1)
    cj = np.minimum(np.maximum(np.floor(x / stride + 0.5), 0.0), gw - 1)
    return group_bases(group, gh, gw) + ci * (gw + 2 * PAD) + cj


def group_bases(group: np.ndarray, gh: int, gw: int) -> np.ndarray:
    """The key of cell (0, 0) of each group, as float64 (a cell's key adds row x row step + column)."""
    return (np.asarray(group, dtype=np.float64) * (gh + 2 * PAD) + PAD) * (gw + 2 * PAD) + PAD


def neighbour_offsets(gw: int, reach: int) -> tuple[int, ...]:
    """Key steps from a cell to every cell at most `reach` rows and columns away (itself included)."""
    row = gw + 2 * PAD
    return tuple(di * row + dj for di in range(-reach, reach + 1) for dj in range(-reach, reach + 1))


def index_by_cell(rows: np.ndarray, group: np.ndarray, x: np.ndarray, y: np.ndarray, stride: int,
                  gh: int, gw: int) -> dict[int, list[list[float]]]:
    """Rows keyed by (group, nearest field cell of (x, y)) as in `cell_key`, as lists for fast lookups."""
    keys = cell_keys(group, x, y, stride, gh, gw).astype(np.int64)
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    as_lists = rows[order].tolist()
    uniq, starts = np.unique(keys, return_index=True)
    ends = np.append(starts[1:], len(keys))
    return {k: as_lists[a:b] for k, a, b in zip(uniq.tolist(), starts.tolist(), ends.tolist())}


@dataclass(frozen=True, slots=True)
class CellTable:
    """Rows filed by key (see `cell_key`), sorted by key; the rows of one key keep their filing order."""

    keys: np.ndarray   # (n,) float64 (exact integers), ascending
    rows: np.ndarray   # (n, C) float64, in key order
    near: np.ndarray   # (5, 2) key bounds of the 3x3 cells around a cell, row by row (two rows empty)
    far: np.ndarray    # (5, 2) the same for the 5x5 cells

    @classmethod
    def build(cls, rows: np.ndarray, keys: np.ndarray, gw: int) -> "CellTable":
        """File row e under key `keys[e]` (see `cell_keys`) on a grid `gw` cells wide."""
        order = np.argsort(keys, kind="stable")
        row = gw + 2 * PAD
        steps = np.arange(-PAD, PAD + 1) * row
        # searchsorted bounds: [key - reach, key + reach + 0.5) holds the keys of a row's cells
        near = np.where(np.abs(np.arange(-PAD, PAD + 1))[:, None] <= 1, steps[:, None] + [[-1.0, 1.5]], 0.0)
        far = steps[:, None] + [[-2.0, 2.5]]
        return cls(keys[order], np.ascontiguousarray(rows[order], dtype=np.float64), near, far)

    def around(self, keys: np.ndarray, wide: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows filed in the 3x3 cells around each key (5x5 where `wide`).

        Returns per candidate its query and its row, and per query where its candidates start
        and how many there are. A query's candidates are contiguous and come row by row from
        the top, column by column from the left, then in filing order.
        """
        nq = len(keys)
        bounds = np.where(wide[:, None, None], self.far, self.near) + keys[:, None, None]
        edges = np.searchsorted(self.keys, bounds.reshape(-1)).reshape(-1, 2)
        n = edges[:, 1] - edges[:, 0]
        ends = np.cumsum(n)
        total = int(ends[-1]) if nq else 0
        pos = np.arange(total) + np.repeat(edges[:, 0] - ends + n, n)
        count = n.reshape(nq, 2 * PAD + 1).sum(axis=1)
        start = ends[2 * PAD::2 * PAD + 1] - count
        return np.repeat(np.arange(nq), count), self.rows[pos], start, count


@dataclass
class Votes:
    """CIF cells above threshold: type, x, y, confidence."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    c: np.ndarray


def cells_above(field: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(type or bone, row, column) of the cells of a (N, C, H, W) field whose confidence exceeds `threshold`."""
    gh, gw = field.shape[2:]
    flat = np.flatnonzero(field[:, 0] > threshold)
    group, rest = np.divmod(flat, gh * gw)
    i, j = np.divmod(rest, gw)
    return group, i, j


def vote_map(cif: np.ndarray, stride: int, config: DecoderConfig) -> tuple[np.ndarray, float, Votes]:
    """Step 1: (K, H, W) map of the CIF votes, each a 3x3 Gaussian splat; its cell size; the votes.

    The map is not capped: its values count up to 1 (`map_value` caps them where they are read).
    """
    k, _, gh, gw = cif.shape
    cell = stride / config.hr_upsample
    hh, hw = (gh - 1) * config.hr_upsample + 1, (gw - 1) * config.hr_upsample + 1
    t, i, j = cells_above(cif, config.cif_threshold)
    c = cif[t, 0, i, j].astype(np.float64)
    x = cif[t, 1, i, j].astype(np.float64)
    y = cif[t, 2, i, j].astype(np.float64)
    b = np.maximum(cif[t, 3, i, j].astype(np.float64), config.min_sigma)
    # 3x3 splat around the nearest high-resolution cell
    hx, hy = x / cell, y / cell
    cx0, cy0 = np.round(hx), np.round(hy)
    offs = np.array([-1.0, 0.0, 1.0])
    ox = (cx0[:, None, None] + offs[None, None, :])
    oy = (cy0[:, None, None] + offs[None, :, None])
    sig = (np.maximum(b, cell) / cell)[:, None, None]
    w = np.exp(-0.5 * (((ox - hx[:, None, None]) ** 2) + ((oy - hy[:, None, None]) ** 2)) / sig ** 2)
    w = w * (c / config.vote_norm)[:, None, None]
    ox = np.broadcast_to(ox, w.shape).reshape(-1)
    oy = np.broadcast_to(oy, w.shape).reshape(-1)
    tt = np.broadcast_to(t[:, None, None], w.shape).reshape(-1)
    w = w.reshape(-1)
    inside = (ox >= 0) & (ox < hw) & (oy >= 0) & (oy < hh)
    flat = (tt[inside] * hh + oy[inside].astype(np.int64)) * hw + ox[inside].astype(np.int64)
    hr = np.bincount(flat, weights=w[inside], minlength=k * hh * hw).reshape(k, hh, hw)
    return hr, cell, Votes(t, x, y, c)


def map_value(value):
    """A vote map value as the decoder reads it: capped at 1."""
    return np.minimum(value, 1.0)
