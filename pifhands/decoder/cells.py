"""Field cells as lookup keys, and step 1: the CIF vote map.

Growth looks up CIF votes and CAF rows by the field cell nearest to a position. Rows are filed
in dicts keyed by (group, padded cell): `index_by_cell` files many at once (vectorised),
`cell_key` gives the key of one position in the growth loop, and `neighbour_offsets` the key
steps to the cells around it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pifhands.decoder.config import DecoderConfig

#: cells of the index grid carry a border of PAD cells so that neighbourhood lookups need no bounds checks
PAD = 2


def cell_key(group: int, x: float, y: float, stride: int, gh: int, gw: int) -> int:
    """Index key of the (padded) field cell nearest to (x, y); positions off the grid go to its border."""
    ci = int(math.floor(y / stride + 0.5))
    cj = int(math.floor(x / stride + 0.5))
    ci = 0 if ci < 0 else (gh - 1 if ci >= gh else ci)
    cj = 0 if cj < 0 else (gw - 1 if cj >= gw else cj)
    return (group * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD


def neighbour_offsets(gw: int, reach: int) -> tuple[int, ...]:
    """Key steps from a cell to every cell at most `reach` rows and columns away (itself included)."""
    row = gw + 2 * PAD
    return tuple(di * row + dj for di in range(-reach, reach + 1) for dj in range(-reach, reach + 1))


def index_by_cell(rows: np.ndarray, group: np.ndarray, x: np.ndarray, y: np.ndarray, stride: int,
                  gh: int, gw: int) -> dict[int, list[list[float]]]:
    """Rows keyed by (group, nearest field cell of (x, y)) as in `cell_key`, as lists for fast lookups.

    Entry e of `group`, `x`, `y` files row e % len(rows): with entries a multiple of the rows, a
    row is filed under several keys (one list object under each).
    """
    ci = np.clip(np.floor(y / stride + 0.5), 0, gh - 1).astype(np.int64)
    cj = np.clip(np.floor(x / stride + 0.5), 0, gw - 1).astype(np.int64)
    keys = (group.astype(np.int64) * (gh + 2 * PAD) + ci + PAD) * (gw + 2 * PAD) + cj + PAD
    order = np.argsort(keys, kind="stable")
    keys = keys[order]
    if len(rows) == len(keys):
        as_lists = rows[order].tolist()
    else:
        row_lists = rows.tolist()
        as_lists = [row_lists[r] for r in (order % len(rows)).tolist()]
    uniq, starts = np.unique(keys, return_index=True)
    ends = np.append(starts[1:], len(keys))
    return {k: as_lists[a:b] for k, a, b in zip(uniq.tolist(), starts.tolist(), ends.tolist())}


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
    """Step 1: (K, H, W) map of the CIF votes, each a 3x3 Gaussian splat; its cell size; the votes."""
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
    hr = np.asarray(np.bincount(flat, weights=w[inside], minlength=k * hh * hw), dtype=np.float64).reshape(k, hh, hw)
    np.minimum(hr, 1.0, out=hr)
    return hr, cell, Votes(t, x, y, c)
