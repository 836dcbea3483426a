"""The machine-code kernels of compiled growth (see `pifhands.decoder.compiled`, which imports this
module only when Numba is there). Module-level functions, so that Numba can cache them."""
from __future__ import annotations

import numba
import numpy as np

from pifhands.decoder.cells import PAD

njit = numba.njit(cache=True, nogil=True)



@njit
def span(keys, key, reach):
    """Rows filed under keys key - reach .. key + reach (one row of cells)."""
    return np.searchsorted(keys, key - reach), np.searchsorted(keys, key + reach + 0.5)


@njit
def group_base(group, gh, gw):
    """The key of cell (0, 0) of a group (as `cells.group_bases`)."""
    return (float(group) * (gh + 2 * PAD) + PAD) * (gw + 2 * PAD) + PAD


@njit
def cell_offset(x, y, stride, gh, gw):
    """Key offset of the field cell nearest to (x, y) within its group (as `cells.cell_keys`)."""
    ci = np.floor(y / stride + 0.5)
    cj = np.floor(x / stride + 0.5)
    ci = min(max(ci, 0.0), gh - 1.0)
    cj = min(max(cj, 0.0), gw - 1.0)
    return ci * (gw + 2 * PAD) + cj


@njit
def weight(rows, e, x, y, floor):
    """Row e's confidence x Gaussian of its source end's distance from (x, y) (sigma: its spread, at least `floor`)."""
    dx = rows[e, 1] - x
    dy = rows[e, 2] - y
    sig = rows[e, 3] if rows[e, 3] > floor else floor
    return rows[e, 0] * np.exp(-0.5 * (dx * dx + dy * dy) / (sig * sig))


@njit
def connect(keys, rows, base, x, y, floor, stride, gh, gw, average):
    """Best association from (x, y) in the group of key `base`: score, destination x, y, scale."""
    key = base + cell_offset(x, y, stride, gh, gw)
    reach = 2 if 3.0 * floor > 1.5 * stride else 1
    step = float(gw + 2 * PAD)
    best_w = 0.0
    best = -1
    for di in range(-reach, reach + 1):
        lo, hi = span(keys, key + di * step, reach)
        for e in range(lo, hi):
            w = weight(rows, e, x, y, floor)
            if w > best_w:
                best_w = w
                best = e
    if best < 0:
        return 0.0, 0.0, 0.0, 0.0
    bx, by, bs = rows[best, 4], rows[best, 5], rows[best, 7]
    if not average:
        return best_w, bx, by, bs
    tol = 2.0 * (rows[best, 6] if rows[best, 6] > floor else floor)
    tol2 = tol * tol
    cut = 0.3 * best_w
    sw = 0.0
    sx = 0.0
    sy = 0.0
    for di in range(-reach, reach + 1):
        lo, hi = span(keys, key + di * step, reach)
        for e in range(lo, hi):
            w = weight(rows, e, x, y, floor)
            if w > cut:
                px = rows[e, 4]
                py = rows[e, 5]
                if (px - bx) * (px - bx) + (py - by) * (py - by) < tol2:
                    sw += w
                    sx += w * px
                    sy += w * py
    if sw <= 0.0:
        return best_w, bx, by, bs
    return best_w, sx / sw, sy / sw, bs


@njit
def refine(keys, rows, base, x, y, radius, stride, gh, gw):
    """A position pulled towards the CIF votes of its type in the 3x3 cells around it."""
    key = base + cell_offset(x, y, stride, gh, gw)
    step = float(gw + 2 * PAD)
    r2 = radius * radius
    sw = 0.0
    sx = 0.0
    sy = 0.0
    for di in range(-1, 2):
        lo, hi = span(keys, key + di * step, 1)
        for e in range(lo, hi):
            vx = rows[e, 1]
            vy = rows[e, 2]
            d2 = (vx - x) * (vx - x) + (vy - y) * (vy - y)
            if d2 < 4.0 * r2:
                w = rows[e, 0] * np.exp(-0.5 * d2 / r2)
                sw += w
                sx += w * vx
                sy += w * vy
    if sw < 1e-3:
        return x, y
    return sx / sw, sy / sw


@njit
def grow(keys, rows, hr, cell, stride, gh, gw, vote_group, t_start, t_count, t_src, t_dst, t_out, t_back,
         scores, types, xs, ys, scales, min_sigma, min_r, reverse_match, refine_with_cif, cap):
    k, hh, hw = hr.shape
    out = np.zeros((cap, k, 4))
    taken = np.empty(cap, dtype=np.int64)
    claim = np.empty((k, cap, 3))
    n_claim = np.zeros(k, dtype=np.int64)
    n = 0
    for s in range(len(scores)):
        if n >= cap:
            break
        t = types[s]
        x = xs[s]
        y = ys[s]
        on_joint = False
        for c in range(n_claim[t]):
            dx = x - claim[t, c, 0]
            dy = y - claim[t, c, 1]
            if dx * dx + dy * dy < claim[t, c, 2]:
                on_joint = True
                break
        if on_joint:
            continue
        state = out[n]
        if refine_with_cif:
            base = group_base(vote_group + t, gh, gw)
            x, y = refine(keys, rows, base, x, y, max(min_sigma, 0.5 * scales[s]), stride, gh, gw)
        state[t, 0] = x
        state[t, 1] = y
        state[t, 2] = scores[s]
        state[t, 3] = scales[s]
        for e in range(t_start[t], t_start[t] + t_count[t]):
            src = t_src[e]
            if state[src, 2] <= 0.0:
                continue
            sx = state[src, 0]
            sy = state[src, 1]
            ss = state[src, 3]
            floor = max(0.5 * ss, min_sigma)
            base = group_base(t_out[e], gh, gw)
            score, nx, ny, nscale = connect(keys, rows, base, sx, sy, floor, stride, gh, gw, True)
            if score <= 0.0:
                continue
            nfloor = max(0.5 * nscale, min_sigma)
            if reverse_match:
                base = group_base(t_back[e], gh, gw)
                rs, rx, ry, _ = connect(keys, rows, base, nx, ny, nfloor, stride, gh, gw, False)
                tol = max(max(3.0 * floor, ss), 2.0)
                if rs <= 0.0 or (rx - sx) * (rx - sx) + (ry - sy) * (ry - sy) > tol * tol:
                    continue
            dst = t_dst[e]
            if refine_with_cif:
                base = group_base(vote_group + dst, gh, gw)
                nx, ny = refine(keys, rows, base, nx, ny, nfloor, stride, gh, gw)
            ix = min(max(int(nx / cell + 0.5), 0), hw - 1)
            iy = min(max(int(ny / cell + 0.5), 0), hh - 1)
            value = np.sqrt(score * min(hr[dst, iy, ix], 1.0))
            state[dst, 0] = nx
            state[dst, 1] = ny
            state[dst, 2] = value if value > 1e-6 else 1e-6
            state[dst, 3] = nscale
        for j in range(k):
            if state[j, 2] > 0.0:
                r = state[j, 3] if state[j, 3] > min_r else min_r
                c = n_claim[j]
                claim[j, c, 0] = state[j, 0]
                claim[j, c, 1] = state[j, 1]
                claim[j, c, 2] = r * r
                n_claim[j] = c + 1
        taken[n] = s
        n += 1
    return out[:n], taken[:n]
