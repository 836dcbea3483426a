"""Ring-finger width (pifhands.ringsize): one frame on constructed fingers, the failure checks, the
combining functions against a separate computation, the size tables and the thesis's rule."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pifhands.depth.camera import Intrinsics, project
from pifhands.ringsize import (ISO_8653, UK, US, RingSizeConfig, density_mode, measure_width, median_estimate,
                               size_for, sizes_for, thesis_size)
from pifhands.ringsize.synth import RingHandConfig, hand_side_ok, render_frames
from pifhands.synthetic.depth import render_capsules

INTR = Intrinsics(fx=600.0, fy=600.0, cx=319.5, cy=239.5)


def scene(capsules, holes: float = 0.0, seed: int = 0) -> np.ndarray:
    """A clean depth map (mm) of capsules (a, b, radius) in front of a wall at 900 mm."""
    a = np.array([c[0] for c in capsules], float)
    b = np.array([c[1] for c in capsules], float)
    r = np.array([c[2] for c in capsules], float)
    depth, _ = render_capsules(a, b, r, np.ones(len(a), np.uint16), INTR, 640, 480, np.full((480, 640), 900.0))
    if holes:
        depth[np.random.default_rng(seed).random(depth.shape) < holes] = np.nan
    return depth


def finger(base, tip, radius=9.0):
    return (np.asarray(base, float), np.asarray(tip, float), radius)


def measure(depth, base, nxt, config=RingSizeConfig()):
    base, nxt = np.asarray(base, float), np.asarray(nxt, float)
    uv = project(np.stack([base, nxt]), INTR)
    return measure_width(depth, INTR, uv[0], uv[1], base, nxt, config)


BASE, NEXT = [-5.0, 20.0, 500.0], [15.0, -15.0, 505.0]  # a 40 mm bone, slanted across the image


def test_clean_cylinder_width():
    result = measure(scene([finger(BASE, NEXT)]), BASE, NEXT)
    assert result.ok, result.reason
    assert abs(result.width_mm - 18.0) < 0.3
    assert result.raw_width_mm < result.width_mm  # the thesis's raw edge mean falls short of the edge


def test_neighbouring_finger_touching_is_a_leak():
    side = np.array([17.0, 9.7, 0.0]) / np.linalg.norm([17.0, 9.7]) * 18.3  # beside it, 0.3 mm apart
    depth = scene([finger(BASE, NEXT), finger(np.add(BASE, side), np.add(NEXT, side))])
    result = measure(depth, BASE, NEXT)
    assert not result.ok and result.kind == "leak", result.reason


def test_too_few_points():
    result = measure(scene([finger(BASE, NEXT)], holes=0.97), BASE, NEXT)
    assert not result.ok and result.kind == "too-few-points", result.reason


def test_edge_on_finger():
    base, nxt = [0.0, 0.0, 500.0], [3.0, 2.0, 460.0]  # pointing at the camera
    result = measure(scene([finger(base, nxt)]), base, nxt)
    assert not result.ok and result.kind == "edge-on", result.reason


def test_finger_behind_a_nearer_one_is_occluded():
    cross = finger([-40.0, -3.0, 470.0], [40.0, -3.0, 470.0], 8.0)  # across the ring finger, in front
    result = measure(scene([finger(BASE, NEXT), cross]), BASE, NEXT,
                     RingSizeConfig(centre_fraction=0.62))
    assert not result.ok and result.kind in ("occluded", "leak", "no-depth"), result.reason


def test_synthetic_hand_frames_measure_their_width():
    config = RingHandConfig(ring_width_mm=20.0)
    widths = []
    for f in render_frames(config, 6, seed=3):
        assert hand_side_ok(f, "right")
        r = measure_width(f.depth_mm, f.intrinsics, f.joints_2d[13], f.joints_2d[14], f.joints_3d[13], f.joints_3d[14])
        if r.ok:
            widths.append(r.width_mm)
    assert len(widths) >= 3
    assert abs(np.median(widths) - 20.0) < 0.8


# ---- combining -------------------------------------------------------------------------------
def _manual_density(x, grid):
    """Gaussian KDE (Scott's factor n^-1/5) and the skew-normal 2 phi(z) Phi(a z) / scale, averaged."""
    from scipy import special, stats
    n = len(x)
    h = x.std(ddof=1) * n ** (-1 / 5)
    kde = np.exp(-0.5 * ((grid[:, None] - x[None]) / h) ** 2).sum(1) / (n * h * math.sqrt(2 * math.pi))
    a, loc, scale = stats.skewnorm.fit(x)
    z = (grid - loc) / scale
    skew = 2 * np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi) * 0.5 * (1 + special.erf(a * z / math.sqrt(2))) / scale
    return 0.5 * (kde + skew)


def test_density_mode_matches_a_separate_computation():
    x = np.random.default_rng(1).gamma(4.0, 0.3, 25) + 17.0
    grid = np.linspace(x.min() - 2, x.max() + 2, 40001)
    expected = grid[np.argmax(_manual_density(x, grid))]
    assert abs(density_mode(x) - expected) < 0.01
    assert density_mode(np.array([18.2, 18.2, 18.2])) == 18.2


def test_median_bootstrap_matches_a_separate_computation():
    x = np.random.default_rng(2).normal(18.0, 0.5, 31)
    got = median_estimate(x, n_boot=500, interval=0.9, seed=7)
    rng = np.random.default_rng(7)
    meds = np.median(x[rng.integers(0, len(x), (500, len(x)))], axis=1)
    assert got.width_mm == np.median(x)
    assert got.low_mm == pytest.approx(np.percentile(meds, 5)) and got.high_mm == pytest.approx(np.percentile(meds, 95))


# ---- sizes -------------------------------------------------------------------------------------
def test_size_tables():
    assert ISO_8653[0] == ("41", 41.0) and ISO_8653[-1] == ("76", 76.0)
    us = dict(US)
    assert us["8"] / math.pi == pytest.approx(11.633 + 8 * 0.8128, abs=1e-3)  # 0.458 in + 8 x 0.032 in
    uk = dict(UK)
    assert uk["A"] == pytest.approx(us["1/2"]) and uk["P"] == pytest.approx(us["8"])
    assert size_for(18.0, ISO_8653) == "57"                   # 56.5 mm around
    assert size_for(18.0, ISO_8653, "up") == "57" and size_for(17.9, ISO_8653, "up") == "57"
    assert size_for(us["8"] / math.pi, US) == "8" and size_for(us["8"] / math.pi, UK) == "P"
    assert size_for(5.0, ISO_8653) is None and size_for(float("nan"), US) is None


def test_thesis_rule():
    assert [thesis_size(w) for w in (17.7, 17.65, 17.5, 18.0, 18.66)] == [18, 19, 19, 20, 19]
    s = sizes_for(17.7)
    assert s["thesis_diameter_mm"] == 18 and s["thesis_iso_8653"] == "57"
    assert s["inner_circumference_mm"] == pytest.approx(math.pi * 17.7, abs=1e-3)


# ---- the 'interval' silhouette edge ----------------------------------------------------------------
def test_interval_edges_on_constructed_scanlines():
    from pifhands.ringsize.edges import interval_edges
    nan = np.nan
    rows = [[500, 900, 900, 900, 900, 900, 900, 900, 900, 900],   # clean: the edge half a pixel out
            [500, 700, 900, 900, 900, 900, 900, 900, 900, 900],   # one mixed pixel: a full pixel
            [500, nan, nan, 900, 900, 900, 900, 900, 900, 900],   # two holes: 1.5 pixels
            [500, 503, 900, 900, 900, 900, 900, 900, 900, 900],   # a grazing finger pixel: 1.5
            [500, 650, 750, 900, 900, 900, 900, 900, 900, 900],   # both edge pixels mixed: 1.5
            [500, 450, 900, 900, 900, 900, 900, 900, 900, 900],   # something nearer: left out
            [500, 800, 500, 500, 900, 900, 900, 900, 900, 900],   # something beside it: left out
            [500, nan, nan, nan, nan, nan, nan, nan, nan, nan]]   # no background: left out
    depth = np.array(rows, float)
    pixels = np.stack([np.zeros(len(rows), int), np.arange(len(rows))], axis=1)
    outward = np.tile([1, 0], (len(rows), 1))
    offset, ok, beyond, _ = interval_edges(depth, pixels, outward, depth[:, 0], 1.0, 4.0, 15.0, 10.0, reach=6)
    assert ok.tolist() == [True] * 5 + [False] * 3
    assert offset[:5].tolist() == [0.5, 1.0, 1.5, 1.5, 1.5]
    assert beyond[:5].tolist() == [0, 0, 0, 1, 0]


def test_interval_edge_under_flying_pixels():
    from pifhands.synthetic.depth import DepthWorldConfig, sensor
    clean = scene([finger(BASE, NEXT)])
    widths = {"interval": [], "clean": []}
    for seed in range(3):
        depth = sensor(clean, np.random.default_rng(seed), DepthWorldConfig(noise_mm_at_1m=0.0, hole_share=0.0,
                                                                             flying_share=0.5))
        for method in widths:
            r = measure(depth, BASE, NEXT, RingSizeConfig(edge_method=method))
            assert r.ok, r.reason
            widths[method].append(r.width_mm)
    assert abs(np.mean(widths["interval"]) - 18.0) < 0.2 and min(widths["interval"]) > 17.6
    with pytest.raises(ValueError):
        RingSizeConfig(edge_method="nope")
