"""The 3D fixture readers (RHD, InterHand2.6M): camera round trip, agreement with RHD's own 2D, chirality."""
from __future__ import annotations

import numpy as np

from pifhands.depth.camera import Intrinsics, back_project, project
from pifhands.lifter.fixtures3d import INTERHAND_NAMES, RHD_NAMES, read_fixture_hands, source_index
from pifhands.skeletons.anatomy import chirality
from pifhands.skeletons import get_model
from tests.helpers import FIXTURES, needs_fixture

SAMPLES = "mmpose_samples"


def test_name_tables_are_permutations_of_the_hand_model():
    names = get_model("hand").keypoints
    for table in (RHD_NAMES, INTERHAND_NAMES):
        idx = source_index(table)
        assert sorted(idx.tolist()) == list(range(21))
        assert [table[i] for i in idx] == list(names)
    assert RHD_NAMES[1] == "thumb4" and INTERHAND_NAMES[-1] == "wrist"


@needs_fixture(f"{SAMPLES}/rhd/test_rhd.json", f"{SAMPLES}/interhand2.6m/test_interhand2.6m_joint_3d.json")
def test_fixture_hands_round_trip_and_chirality():
    hands = read_fixture_hands(FIXTURES / SAMPLES)
    assert [h.dataset for h in hands].count("rhd") == 3 and [h.dataset for h in hands].count("interhand2.6m") == 6
    km = get_model("hand")
    (hand,) = km.hands()
    for h in hands:
        intr = Intrinsics(**h.intrinsics)
        uv = project(h.joints_mm, intr)
        back = back_project(uv, h.joints_mm[:, 2], intr)
        assert np.abs(project(back, intr) - uv).max() <= 0.1
        assert np.abs(back - h.joints_mm).max() <= 0.2
        if h.keypoints_2d is not None:  # RHD's own 2D labels agree with its 3D and camera
            assert np.abs(uv - h.keypoints_2d).max() < 0.5
        # anatomy: the palm's bone (wrist -> middle MCP) is a palm's length
        assert 60.0 < np.linalg.norm(h.joints_mm[km.index("middle1")] - h.joints_mm[0]) < 120.0
        sign = chirality(h.joints_mm[None], hand)[0]
        assert sign == (1.0 if h.side == "right" else -1.0), (h.dataset, h.file_name, h.side)
