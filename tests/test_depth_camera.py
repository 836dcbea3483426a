"""Camera intrinsics: projection and back-projection invert each other (with OpenCV distortion too),
and a bad intrinsics file is one clear error."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pifhands.depth.camera import Intrinsics, back_project, project, read_intrinsics, undistort_points
from pifhands.errors import UserError


@pytest.mark.parametrize("distortion", [None, (0.12, -0.05, 0.001, -0.002, 0.01)])
def test_project_back_project_round_trip(distortion):
    intr = Intrinsics(fx=610.0, fy=600.0, cx=321.5, cy=239.0, distortion=distortion)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-250, -200, 300], [250, 200, 1500], (500, 3))
    uv = project(pts, intr)
    back = back_project(uv, pts[:, 2], intr)
    assert np.abs(back - pts).max() <= 0.2  # mm
    assert np.abs(project(back, intr) - uv).max() <= 0.1  # px
    if distortion is None:  # the pinhole formula, written out
        assert np.allclose(uv[:, 0], 610.0 * pts[:, 0] / pts[:, 2] + 321.5)
        assert np.allclose(back[:, 1], (uv[:, 1] - 239.0) * pts[:, 2] / 600.0)
    else:  # distortion moves the points, undistortion brings them back to the pinhole image
        ideal = np.stack([610.0 * pts[:, 0] / pts[:, 2] + 321.5, 600.0 * pts[:, 1] / pts[:, 2] + 239.0], 1)
        assert np.abs(uv - ideal).max() > 1.0
        assert np.abs(undistort_points(uv, intr) - ideal).max() < 1e-3


def test_points_behind_the_camera_project_to_nan():
    uv = project(np.array([[0.0, 0.0, -5.0], [1.0, 2.0, 100.0]]), Intrinsics(500, 500, 0, 0))
    assert np.isnan(uv[0]).all() and np.isfinite(uv[1]).all()


def test_read_intrinsics(tmp_path):
    good = tmp_path / "cam.json"
    good.write_text(json.dumps({"fx": 500, "fy": 501, "cx": 320, "cy": 240, "distortion": [0.1, 0, 0, 0],
                                "depth_scale_mm": 0.25}))
    intr = read_intrinsics(good)
    assert (intr.fx, intr.fy, intr.distortion, intr.depth_scale_mm) == (500.0, 501.0, (0.1, 0.0, 0.0, 0.0), 0.25)
    cases = {"missing.json": None, "broken.json": "{fx: 1", "list.json": "[1, 2]",
             "nofx.json": json.dumps({"fy": 1, "cx": 0, "cy": 0}),
             "neg.json": json.dumps({"fx": -1, "fy": 1, "cx": 0, "cy": 0}),
             "dist.json": json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "distortion": [0.1, 0.2, 0.3]}),
             "typo.json": json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0, "fz": 3})}
    for name, text in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(UserError) as err:
            read_intrinsics(path)
        assert "\n" not in str(err.value) and str(path.name) in str(err.value)
