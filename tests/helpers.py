"""Small builders shared by the tests."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import get_model

#: the shared fixtures folder beside the checkout, or PIFHANDS_FIXTURES (may not exist: tests skip)
FIXTURES = Path(os.environ.get("PIFHANDS_FIXTURES", Path(__file__).resolve().parents[2] / "shared" / "fixtures"))


def needs_fixture(*relative: str):
    """Skip unless every named path below the fixtures folder exists."""
    missing = [r for r in relative if not (FIXTURES / r).exists()]
    return pytest.mark.skipif(bool(missing), reason=f"shared fixture(s) not present: {', '.join(missing)}")


def posed_instance(model: str, center: tuple[float, float], size: float, visibility: float = 2.0,
                   angle: float = 0.0) -> Annotation:
    """An instance of the model's reference pose, scaled to `size` px and centred at `center`."""
    km = get_model(model)
    pose = np.asarray(km.pose, dtype=np.float64)
    pose = pose - pose.mean(axis=0)
    pose = pose / np.ptp(pose, axis=0).max() * size
    c, s = np.cos(angle), np.sin(angle)
    pose = pose @ np.array([[c, -s], [s, c]]).T
    xy = pose + np.asarray(center)
    return Annotation(model, np.c_[xy, np.full(km.n_keypoints, visibility)])
