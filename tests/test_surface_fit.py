"""The sphere fit that gives a joint its depth from the shape of the surface around it."""
from __future__ import annotations

import numpy as np
import pytest

from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.lifting import MEASURED, lift_keypoints, window_depths
from pifhands.depth.surface_fit import fit_spheres, radius_scales

SIZE = 161
INTR = Intrinsics(fx=600.0, fy=600.0, cx=80.0, cy=80.0)


def sphere_depth(centre: np.ndarray, radius: float) -> np.ndarray:
    """Exact z-buffer (mm) of one sphere over an empty scene (inf: no surface)."""
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    rays = np.stack([(xs - INTR.cx) / INTR.fx, (ys - INTR.cy) / INTR.fy, np.ones_like(xs)], axis=2)
    a = (rays ** 2).sum(axis=2)
    b = rays @ centre
    disc = b ** 2 - a * (centre @ centre - radius ** 2)
    return np.where(disc >= 0, (b - np.sqrt(np.maximum(disc, 0.0))) / a, np.inf)


def fit_one(depth: np.ndarray, centre: np.ndarray, assumed: float, config: LiftConfig = LiftConfig()):
    uv = np.array([[INTR.fx * centre[0] / centre[2] + INTR.cx, INTR.fy * centre[1] / centre[2] + INTR.cy]])
    surface = window_depths(depth, uv, np.array([2]))
    return fit_spheres(depth, INTR, uv, surface, np.array([assumed]), config)


def test_a_sphere_is_found_on_its_ray_with_noise_and_holes():
    rng = np.random.default_rng(0)
    for true_r, assumed in ((50.0, 40.0), (40.0, 50.0)):
        centre = np.array([60.0, -40.0, 2000.0])
        depth = sphere_depth(centre, true_r) + rng.normal(0.0, 1.0, (SIZE, SIZE))
        depth[rng.random((SIZE, SIZE)) < 0.2] = np.nan
        fit = fit_one(depth, centre, assumed)
        assert fit.accepted[0]
        assert abs(fit.z_mm[0] - centre[2]) < 2.5  # the assumed radius alone would be 10 mm off
        assert abs(fit.radius_mm[0] - true_r) < 2.0
        assert 0.7 < fit.noise_mm[0] < 1.4


def test_depth_noise_does_not_pull_the_centre_forward():
    # residuals along the rays, where the noise is: a geometric-distance fit of the same caps put the
    # centres 18 mm too near on average
    rng = np.random.default_rng(1)
    errors = []
    for _ in range(12):
        centre = np.array([rng.uniform(-100, 100), rng.uniform(-100, 100), 3000.0])
        depth = sphere_depth(centre, 50.0) + rng.normal(0.0, 9.0, (SIZE, SIZE))
        fit = fit_one(depth, centre, 50.0)
        if fit.accepted[0]:
            errors.append(fit.z_mm[0] - centre[2])
    assert len(errors) >= 10
    assert abs(np.mean(errors)) < 3.0


def test_a_disk_that_shows_another_surface_gives_no_wrong_depth():
    centre = np.array([0.0, 0.0, 2000.0])
    depth = sphere_depth(centre, 50.0)
    depth[:, 81:] = np.minimum(depth[:, 81:], 1930.0)  # a flat occluder over half the disk, in the band
    depth += np.random.default_rng(2).normal(0.0, 1.0, depth.shape)
    fit = fit_one(depth, centre, 50.0)
    assert not fit.accepted[0] or abs(fit.z_mm[0] - centre[2]) < 2.0


def test_a_plane_is_not_a_sphere():
    depth = np.full((SIZE, SIZE), 2000.0) + np.random.default_rng(3).normal(0.0, 1.0, (SIZE, SIZE))
    fit = fit_one(depth, np.array([0.0, 0.0, 2050.0]), 50.0)
    assert not fit.accepted[0]


def test_radius_scales_take_each_parts_median():
    fitted = np.array([[10.0, 12.0, np.nan, 30.0], [np.nan, np.nan, np.nan, np.nan]])
    accepted = np.isfinite(fitted)
    scale = radius_scales(fitted, np.array([10.0, 10.0, 10.0, 20.0]), accepted, [np.array([0, 1, 2]), np.array([3])])
    np.testing.assert_allclose(scale[0], [1.1, 1.1, 1.1, 1.5])
    np.testing.assert_allclose(scale[1], 1.0)


def test_lifting_a_joint_uses_the_fitted_sphere_and_reports_its_radius():
    from pifhands.skeletons import get_model

    model = get_model("body-mpii")
    j = model.index("pelvis")
    assumed = model.surface_offset_mm[j]
    centre = np.array([0.0, 0.0, 1800.0])
    depth = sphere_depth(centre, 0.8 * assumed)
    depth = np.where(np.isfinite(depth), depth, 4000.0) + np.random.default_rng(4).normal(0.0, 1.0, depth.shape)
    kps = np.zeros((1, model.n_keypoints, 3))
    kps[0, j] = [INTR.cx, INTR.cy, 1.0]
    on = lift_keypoints(kps, depth, INTR, model)
    off = lift_keypoints(kps, depth, INTR, model, LiftConfig(surface_fit=False, radius_scale=False))
    assert on.status[0, j] == MEASURED
    assert abs(on.points[0, j, 2] - centre[2]) < 2.0
    assert abs(off.points[0, j, 2] - centre[2]) > 15.0  # 20 % of 110 mm
    assert abs(on.radius_mm[0, j] - 0.8 * assumed) < 3.0
    assert off.radius_mm[0, j] == assumed


def test_fit_settings_are_checked():
    with pytest.raises(ValueError, match="fit_radius_range"):
        LiftConfig(fit_radius_range=(1.2, 1.5))
    with pytest.raises(ValueError, match="fit_inlier_share"):
        LiftConfig(fit_inlier_share=1.5)


def test_row_median_matches_numpy_over_the_valid_values():
    from pifhands._util.arrays import row_nanmedian

    rng = np.random.default_rng(5)
    values = rng.normal(size=(6, 9))
    valid = rng.random((6, 9)) < 0.6
    valid[0] = False
    got = row_nanmedian(np.where(valid, values, np.nan))
    assert np.isnan(got[0])
    for i in range(1, 6):
        if valid[i].any():
            assert got[i] == pytest.approx(np.median(values[i][valid[i]]))


def test_the_lift_option_switches_the_fit():
    import argparse

    from pifhands.cli.lift import add_lift_arguments, lift_config_from_args

    parser = argparse.ArgumentParser()
    add_lift_arguments(parser, required=False)
    assert lift_config_from_args(parser.parse_args([])).surface_fit
    plain = lift_config_from_args(parser.parse_args(["--surface-fit", "offsets"]))
    assert not plain.surface_fit and not plain.radius_scale


def test_a_distorted_camera_fits_along_the_undistorted_rays():
    from pifhands.depth.camera import project

    # the sphere seen 0.28 focal lengths off the axis, where this lens moves pixels by about 3 %
    intr = Intrinsics(fx=600.0, fy=600.0, cx=-40.0, cy=-40.0, distortion=(-0.4, 0.1, 0.0, 0.0, 0.0))
    centre = np.array([300.0, 300.0, 1500.0])
    # the z-buffer a distorted camera records: each pixel's undistorted ray against the sphere
    from pifhands.depth.camera import undistort_points
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    und = undistort_points(np.stack([xs.ravel(), ys.ravel()], axis=1), intr)
    rays = np.stack([(und[:, 0] - intr.cx) / intr.fx, (und[:, 1] - intr.cy) / intr.fy, np.ones(len(und))], axis=1)
    a, b = (rays ** 2).sum(axis=1), rays @ centre
    disc = b ** 2 - a * (centre @ centre - 40.0 ** 2)
    depth = np.where(disc >= 0, (b - np.sqrt(np.maximum(disc, 0.0))) / a, np.nan).reshape(SIZE, SIZE)
    uv = project(centre[None], intr)
    fit = fit_spheres(depth, intr, uv, window_depths(depth, uv, np.array([2])), np.array([32.0]))
    assert fit.accepted[0] and abs(fit.z_mm[0] - centre[2]) < 0.5 and abs(fit.radius_mm[0] - 40.0) < 0.5
