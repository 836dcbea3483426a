"""hand-pck against a case computed by hand, and the protocol registry (defaults, dispatch, stats files)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pifhands.annotations.sample import Annotation, Sample
from tests.helpers import FIXTURES, needs_fixture, posed_instance


def _hand(origin, box, errors_px):
    """A `hand` ground truth at integer positions and its prediction moved by errors_px[k] along x."""
    xy = np.array([[origin[0] + 3 * (k % 5), origin[1] + 4 * (k // 5)] for k in range(21)], dtype=np.float64)
    gt = Annotation("hand", np.c_[xy, np.full(21, 2.0)], bbox=np.asarray(box, dtype=np.float64))
    pred = Annotation("hand", np.c_[xy + np.c_[errors_px, np.zeros(21)], np.ones(21)], score=0.9)
    return gt, pred


def test_hand_pck_epe_auc_equal_the_hand_computation():
    from pifhands.evaluation.protocols.handpck import hand_pck

    k = np.arange(21, dtype=np.float64)
    a_gt, a_pred = _hand((100, 100), (90, 90, 97, 50), k)  # normaliser 97: PCK@0.2 limit 19.4 px
    b_gt, b_pred = _hand((600, 400), (590, 390, 40, 83), 2 * k)  # normaliser 83: limit 16.6 px
    sample = Sample(1, "a.png", 800, 600, "hand", annotations=[a_gt, b_gt])
    got = hand_pck([sample], {1: [b_pred, a_pred]}, "hand")["hand"]
    # PCK@0.2: joint k is right in A when k < 19.4 (k <= 19), in B when 2k < 16.6 (k <= 8);
    # averaged over the 21 joints of two hands: (20 + 9) / 42
    assert got["PCK@0.2"] == pytest.approx(29 / 42, abs=1e-9)
    # EPE: (0 + 1 + ... + 20) + 2 (0 + ... + 20) over 42 keypoints
    assert got["EPE"] == pytest.approx((210 + 420) / 42, abs=1e-9)
    # AUC: thresholds t = 1.5 i (i = 0..19); right when error < t (strictly): in A the k < t
    # (ceil(t) of them, at most 21), in B the k < t / 2 (ceil(t / 2)); the sums over i are
    # 266 (A) and 150 (B)
    assert got["AUC"] == pytest.approx((266 + 150) / 42 / 20, abs=1e-9)
    assert got["n_hands"] == 2 and got["n_paired"] == 2


def test_an_unpaired_hand_counts_as_missed():
    from pifhands.evaluation.protocols.handpck import hand_pck

    a_gt, a_pred = _hand((100, 100), (90, 90, 97, 50), np.zeros(21))
    b_gt, _ = _hand((600, 400), (590, 390, 40, 83), np.zeros(21))
    got = hand_pck([Sample(1, "a.png", 800, 600, "hand", annotations=[a_gt, b_gt])], {1: [a_pred]}, "hand")["hand"]
    assert got["PCK@0.2"] == pytest.approx(0.5) and got["EPE"] == pytest.approx(0.0) and got["n_paired"] == 1


def test_defaults_follow_the_datasets_authors():
    from pifhands.evaluation.protocols import PROTOCOLS, default_protocol

    assert default_protocol("coco-wholebody") == "coco-wholebody" and default_protocol("mpii") == "mpii-pckh"
    assert {default_protocol(d) for d in ("onehand10k", "freihand", "rhd", "panoptic", "mpii-nzl")} == {"hand-pck"}
    assert default_protocol("synthetic") == "oks-handbox"
    assert set(PROTOCOLS) == {"coco-wholebody", "coco", "mpii-pckh", "hand-pck", "oks-handbox"}


def test_named_protocols_dispatch_to_their_definitions():
    from pifhands.errors import UserError
    from pifhands.evaluation.coco import evaluate_oks_parts
    from pifhands.evaluation.pck import mpii_pckh
    from pifhands.evaluation.protocols import evaluate_protocol

    gt = posed_instance("hand-body-nzl", (200.0, 150.0), 160.0)
    pred = posed_instance("hand-body-nzl", (201.0, 151.0), 160.0)
    pred.score = 0.8
    samples = [Sample(1, "a.png", 400, 300, "hand-body-nzl", annotations=[gt])]
    got = evaluate_protocol("oks-handbox", samples, {1: [pred]}, "hand-body-nzl")
    assert got["protocol"] == "oks-handbox" and got["results"] == evaluate_oks_parts(samples, {1: [pred]},
                                                                                     "hand-body-nzl")

    body = posed_instance("body-mpii", (200.0, 150.0), 200.0)
    body.extra["head_size"] = 30.0
    moved = posed_instance("body-mpii", (206.0, 150.0), 200.0)
    mpii = [Sample(2, "b.png", 400, 300, "body-mpii", annotations=[body])]
    assert evaluate_protocol(None, mpii, {2: [moved]}, "body-mpii", "mpii")["results"] == mpii_pckh(mpii, {2: [moved]})
    # a default that does not apply is recorded with its reason; one asked for is an error
    assert "error" in evaluate_protocol(None, samples, {1: [pred]}, "hand-body-nzl", "mpii")
    with pytest.raises(UserError):
        evaluate_protocol("mpii-pckh", samples, {1: [pred]}, "hand-body-nzl")
    with pytest.raises(UserError):
        evaluate_protocol("coco-wholebody", samples, {1: [pred]}, "hand-body-nzl")  # no COCO-WholeBody truth


def test_arms_part_and_whole_instances_use_the_persons_area():
    from pifhands.evaluation.coco import KEYPOINT_BOX_ENLARGE, oks_area
    from pifhands.skeletons import get_model

    km = get_model("hand-body-nzl")
    gt = posed_instance("hand-body-nzl", (200.0, 150.0), 160.0)
    tight = oks_area(gt, km, list(km.parts["body"]))
    gt.extra["person_area"] = 12345.0
    assert tight != 12345.0
    assert oks_area(gt, km, list(km.parts["body"])) == 12345.0 and oks_area(gt, km) == 12345.0
    lo, hi = gt.keypoints[:21, :2].min(axis=0), gt.keypoints[:21, :2].max(axis=0)
    assert oks_area(gt, km, list(km.parts["left_hand"])) == pytest.approx(np.prod(hi - lo) * KEYPOINT_BOX_ENLARGE ** 2)


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_every_stats_file_records_the_protocol(tmp_path):
    wb = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
    from pifhands.datasets.mapping import to_samples
    from pifhands.datasets.readers.coco import read_wholebody

    samples = to_samples(read_wholebody(wb), "hand-body-nzl", "coco-wholebody")
    results = [{"image_id": s.image_id, "category_id": 1, "keypoints": a.keypoints.reshape(-1).tolist(), "score": 0.9}
               for s in samples for a in s.annotations]
    path = tmp_path / "preds.json"
    path.write_text(json.dumps(results))
    for protocol, expected in ((None, "coco-wholebody"), ("hand-pck", "hand-pck")):
        out = tmp_path / f"stats_{expected}.json"
        cmd = [sys.executable, "-m", "pifhands", "eval", "--model", "hand-body-nzl", "--dataset", "coco-wholebody",
               "--annotations", str(wb), "--predictions", str(path), "--output", str(out)]
        proc = subprocess.run(cmd + (["--protocol", protocol] if protocol else []), capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        recorded = json.loads(out.read_text())["metrics"]["protocol"]
        assert recorded["protocol"] == expected
    assert recorded["results"]["left_hand"]["PCK@0.2"] == pytest.approx(1.0)
    # every labelled left hand is found (AR 1); the wrist-only left hands that hand-body-nzl takes
    # from the body count against the official part's AP (their other 20 joints are absent)
    official = json.loads((tmp_path / "stats_coco-wholebody.json").read_text())["metrics"]["protocol"]["results"]
    assert official["left_hand"]["AR"] == pytest.approx(1.0) and official["body"]["predicted"] is False
