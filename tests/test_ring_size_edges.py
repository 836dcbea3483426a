"""The parallel-edge fit and the background-noise estimate of the 'interval' edge (pifhands.ringsize.edges),
on constructed scanlines and a constructed finger with a neighbour just beyond a narrow gap."""
from __future__ import annotations

import numpy as np
import pytest

from pifhands.depth.camera import Intrinsics, project
from pifhands.ringsize import RingSizeConfig, measure_width
from pifhands.ringsize.edges import background_noise, parallel_edges
from pifhands.synthetic.depth import DepthWorldConfig, render_capsules, sensor

STEP = 0.8  # mm per pixel


def sampled_side(c: float, slope: float, l_side: np.ndarray, phase: float, rng, lose: float = 0.0):
    """One side's scanlines along w (outwards) through pixel centres w = phase + j STEP: the last centre
    inside the edge w = c + slope l and the first outside, each lost (moved one pixel) with chance `lose`."""
    edge = c + slope * l_side
    j = np.floor((edge - phase) / STEP)
    w_in = phase + j * STEP - STEP * (rng.random(len(l_side)) < lose)
    w_out = phase + (j + 1) * STEP + STEP * (rng.random(len(l_side)) < lose)
    return w_in, w_out


def fit(c0, c1, slope, l0, l1, rng, lose=0.0):
    """parallel_edges on two sampled sides (side 1 mirrored: w' = -w, l' = -l, so its line is w' = c1 + slope l')."""
    a_in, a_out = sampled_side(c0, slope, l0, rng.uniform(0, STEP), rng, lose)
    b_in, b_out = sampled_side(c1, slope, -l1, rng.uniform(0, STEP), rng, lose)
    l_all = np.concatenate([l0, -l1])
    side = np.repeat([0, 1], [len(l0), len(l1)])
    return parallel_edges(l_all, np.concatenate([a_in, b_in]), l_all, np.concatenate([a_out, b_out]), side, STEP)


def test_parallel_edges_recover_the_width():
    rng = np.random.default_rng(0)
    slope = 0.13
    truth = 18.0 / np.sqrt(1 + slope ** 2)  # (9 + 9) across the lines, perpendicular to them
    errors, sds = [], []
    for _ in range(20):
        width, sd, c0, c1 = fit(9.0, 9.0, slope, np.arange(-10, 10) * STEP, np.arange(-10, 10) * STEP, rng)
        errors.append(width - truth)
        sds.append(sd)
        assert abs(c0 - 9.0 / np.sqrt(1 + slope ** 2)) < 0.4 and abs(c1 - 9.0 / np.sqrt(1 + slope ** 2)) < 0.4
    assert abs(np.mean(errors)) < 0.03
    assert np.mean(np.abs(errors)) < 0.08  # a fifth of a pixel step, where one scanline alone places it within a step
    assert 0.0 < np.median(sds) < 0.3


def test_parallel_edges_do_not_extrapolate_a_short_side():
    """One side located only on five scanlines far off the centre's cross-section, under lost pixels: the
    common direction comes from both sides, so its edge at l = 0 stays close; a line through its own
    midpoints extrapolates its slope's error."""
    rng = np.random.default_rng(1)
    slope = 0.21
    err_parallel, err_own = [], []
    for _ in range(30):
        l_short = (8 + np.arange(5)) * STEP
        width, _, _, c1 = fit(9.0, 9.0, slope, np.arange(-12, 12) * STEP, l_short, rng, lose=0.5)
        err_parallel.append(c1 - 9.0 / np.sqrt(1 + slope ** 2))
        b_in, b_out = sampled_side(9.0, slope, -l_short, rng.uniform(0, STEP), rng, 0.5)
        err_own.append(np.polyval(np.polyfit(-l_short, 0.5 * (b_in + b_out), 1), 0.0) - 9.0)
    assert np.sqrt(np.mean(np.square(err_parallel))) < 0.5 * np.sqrt(np.mean(np.square(err_own)))
    assert abs(np.mean(err_parallel)) < 0.1


def test_background_noise_stands_up_to_surface_jumps():
    """Where a neighbouring finger lies a few pixels beyond the edge, most deep pairs straddle the wall and
    the finger: the estimate is still the wall's noise (a median-based spread read the jumps: ~100 mm)."""
    rng = np.random.default_rng(2)
    rows = np.full((40, 8), 950.0)
    rows[:26, 1::2] = 505.0  # 26 of 40 scanlines alternate between the wall and a finger: 65 % jump pairs
    d = rows + rng.normal(0.0, 5.0, rows.shape)
    noise = background_noise(d, np.ones_like(d, bool))
    assert 2.5 < noise < 8.0, noise


INTR = Intrinsics(fx=600.0, fy=600.0, cx=319.5, cy=239.5)


def test_finger_beside_a_narrow_gap_under_flying_pixels():
    """A ring finger with a neighbour 3 mm beyond one edge (about 3.5 pixels at 500 mm), flying pixels on
    half the depth edges: the width is still found (the noise estimate once took mixed pixels for the
    background there and read the finger short)."""
    base, nxt = np.array([-5.0, 20.0, 500.0]), np.array([15.0, -15.0, 505.0])
    across = np.array([35.0, 20.0, 0.0]) / np.linalg.norm([35.0, 20.0]) * 21.0  # 18 mm width + 3 mm gap
    a = np.array([base, base + across + [0, 0, 15.0]])
    b = np.array([nxt, nxt + across + [0, 0, 15.0]])
    clean, _ = render_capsules(a, b, np.array([9.0, 9.0]), np.ones(2, np.uint16), INTR, 640, 480,
                               np.full((480, 640), 950.0))
    uv = project(np.stack([base, nxt]), INTR)
    widths = []
    for seed in range(3):
        depth = sensor(clean, np.random.default_rng(seed), DepthWorldConfig(noise_mm_at_1m=4.0, hole_share=0.0,
                                                                             flying_share=0.5))
        r = measure_width(depth, INTR, uv[0], uv[1], base, nxt, RingSizeConfig())
        assert r.ok, r.reason
        widths.append(r.width_mm)
    assert abs(np.mean(widths) - 18.0) < 0.2, widths


def test_edge_fit_options():
    from pifhands.cli.main import build_parser
    from pifhands.cli.ring_size import config_from_args
    args = build_parser().parse_args(["ring-size", "f.png", "--depth", "d", "--intrinsics", "c.json",
                                      "--predictions", "p.json", "--edge-fit", "midpoint", "--fit-scanlines", "12"])
    config = config_from_args(args)
    assert (config.edge_fit, config.fit_scanlines) == ("midpoint", 12)
    assert RingSizeConfig().edge_fit == "parallel"
    with pytest.raises(ValueError):
        RingSizeConfig(edge_fit="nope")


def test_depth_noise_as_large_as_half_the_radius_is_too_noisy():
    """A 9 mm-radius finger at 500 mm: with 2 mm of depth noise it is measured; with 5 mm (0.55 radii) its
    region spreads nearly as much in depth as across, and the frame fails as 'too-noisy'."""
    base, nxt = np.array([-5.0, 20.0, 500.0]), np.array([15.0, -15.0, 505.0])
    clean, _ = render_capsules(base[None], nxt[None], np.array([9.0]), np.ones(1, np.uint16), INTR, 640, 480,
                               np.full((480, 640), 900.0))
    uv = project(np.stack([base, nxt]), INTR)
    for sigma, kind in ((2.0, "ok"), (5.0, "too-noisy")):
        depth = sensor(clean, np.random.default_rng(0), DepthWorldConfig(noise_mm_at_1m=4.0 * sigma, hole_share=0.0,
                                                                         flying_share=0.0))
        r = measure_width(depth, INTR, uv[0], uv[1], base, nxt)
        assert r.kind == kind, r.reason
