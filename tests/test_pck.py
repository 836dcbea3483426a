"""PCKh against a direct computation on MPII's arrays; hand PCK, EPE, AUC, pairing, report and plots.

The MPII expectations are computed here with numpy from the arrays of
`detections_our_format.mat` (read with scipy.io.loadmat), never through our adapters or metric
code; our side reads `detections.mat` through the MPII adapter and scores the predictions
stored in `pos_pred_src` with `score_predictions` (OKS pairing, as for any bottom-up output).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pifhands.annotations.sample import Annotation, Sample
from tests.helpers import FIXTURES

VAL = FIXTURES / "mpii_val_mat"
needs_mpii = pytest.mark.skipif(not ((VAL / "detections.mat").is_file() and
                                     (VAL / "detections_our_format.mat").is_file()),
                                reason="shared fixtures not present")
TOL = 1e-9


# ---- the reference: MPII PCKh on the (16, 2, N) arrays -----------------------------------------
def direct_pckh(pred, gt, missing, headboxes, names, thr):
    """Per-joint PCKh and the standard table from MATLAB-layout arrays (any common coordinate origin)."""
    visible = 1 - missing  # (16, N)
    head = 0.6 * np.linalg.norm(headboxes[1, :, :] - headboxes[0, :, :], axis=0)  # (N,)
    dist = np.linalg.norm(pred - gt, axis=1) / head[None, :]  # (16, N)
    hit = (dist <= thr) * visible
    per_joint = hit.sum(axis=1) / visible.sum(axis=1)
    j = {n: i for i, n in enumerate(names)}
    both = lambda a, b: 0.5 * (per_joint[j[a]] + per_joint[j[b]])  # noqa: E731
    keep = np.array([n not in ("pelv", "thor") for n in names])
    table = {"Head": per_joint[j["head"]], "Shoulder": both("lsho", "rsho"), "Elbow": both("lelb", "relb"),
             "Wrist": both("lwri", "rwri"), "Hip": both("lhip", "rhip"), "Knee": both("lkne", "rkne"),
             "Ankle": both("lank", "rank"), "Mean": hit[keep].sum() / visible[keep].sum()}
    return per_joint, table


def read_arrays():
    import scipy.io as sio

    d = sio.loadmat(str(VAL / "detections_our_format.mat"))
    names = [str(np.asarray(n).reshape(-1)[0]) for n in d["dataset_joints"].reshape(-1)]
    return (d["pos_pred_src"].astype(float), d["pos_gt_src"].astype(float), d["jnt_missing"].astype(float),
            d["headboxes_src"].astype(float), names)


def read_struct_joints(n):
    """(16, 2, N) joint positions and (N,) RELEASE image index straight from detections.mat's structs."""
    import scipy.io as sio

    m = sio.loadmat(str(VAL / "detections.mat"), squeeze_me=True, struct_as_record=False)
    pos = np.zeros((16, 2, n))
    for k, entry in enumerate(np.atleast_1d(m["annolist"])):
        rect = np.atleast_1d(entry.annorect)[0]
        for pt in np.atleast_1d(rect.annopoints.point):
            pos[int(pt.id), :, k] = (float(pt.x), float(pt.y))
    return pos, np.asarray(m["RELEASE_img_index"], dtype=np.int64).reshape(-1)


def our_pckh(exclude=()):
    """PCKh of pos_pred_src via the MPII adapter on detections.mat and score_predictions."""
    from pifhands.datasets.registry import load_source
    from pifhands.evaluation.report import score_predictions

    pred, *_ = read_arrays()
    _, img_index = read_struct_joints(pred.shape[2])
    samples = load_source("mpii", VAL / "detections.mat", "body-mpii")
    drop = set(int(k) for k in exclude)
    for s in samples:  # persons left out of a comparison
        s.annotations = [a for a in s.annotations if a.extra["val_index"] not in drop]
    by_release = {int(s.extra["release_img_index"]): s.image_id for s in samples}
    predictions: dict[int, list[Annotation]] = {}
    rng = np.random.default_rng(0)
    for k in rng.permutation(pred.shape[2]):  # any order: OKS pairing finds each person
        if int(k) in drop:
            continue
        xy = pred[:, :, k] - 1.0  # MATLAB's 1-based pixels -> ours, as the adapter does for the truth
        predictions.setdefault(by_release[int(img_index[k])], []).append(
            Annotation("body-mpii", np.c_[xy, np.ones(16)], score=1.0))
    return score_predictions(samples, predictions, "body-mpii", "mpii")


def assert_table(got: dict, want: dict) -> None:
    for key, value in want.items():
        assert abs(got[key] - float(value)) <= TOL, (key, got[key], float(value))


@needs_mpii
def test_pckh_matches_direct_computation():
    pred, gt, missing, headboxes, names = read_arrays()
    n = pred.shape[2]
    struct_gt, _ = read_struct_joints(n)
    labelled = missing == 0
    # detections_our_format.mat zeroes every ground-truth coordinate where pos_pred_src is exactly 0
    # (17 coordinates of 10 persons); elsewhere it holds detections.mat's joints
    zeroed = (pred == 0) & labelled[:, None, :]
    assert np.all(gt[zeroed] == 0)
    differs = (np.abs(struct_gt - gt) > 1e-3) & labelled[:, None, :]
    assert np.array_equal(differs, zeroed & (struct_gt != 0))
    affected = np.nonzero(zeroed.any(axis=(0, 1)))[0]
    assert 0 < len(affected) <= 20

    # 1) the persons the two files agree on: our pipeline == the arrays, exactly
    keep = np.setdiff1d(np.arange(n), affected)
    stats = our_pckh(exclude=affected)["pckh"]
    for thr in (0.5, 0.1):
        per_joint, table = direct_pckh(pred[:, :, keep], gt[:, :, keep], missing[:, keep], headboxes[:, :, keep],
                                       names, thr)
        assert_table(stats[f"PCKh@{thr:g}"], table)
        ours = stats[f"per_joint@{thr:g}"]
        mpii_order = list(ours)  # body-mpii keeps MPII's joint order, as dataset_joints does
        for i, name in enumerate(mpii_order):
            assert abs(ours[name] - per_joint[i]) <= TOL, (name, ours[name], per_joint[i])
    # the curve: exact wherever no joint of the arrays lies within float32 noise (1e-6 head sizes)
    # of the threshold. Exact ties are common here (integer truth and head boxes, predictions on a
    # 0.1 px grid: one joint sits exactly at 0.09 x a 60 px head), and headboxes_src carries float32
    # noise (139.00000305 for MPII's 139) that decides them differently from detections.mat
    ties = 0
    args = (pred[:, :, keep], gt[:, :, keep], missing[:, keep], headboxes[:, :, keep], names)
    for i, thr in enumerate(stats["curve"]["thresholds"]):
        got = stats["curve"]["Mean"][i]
        lo, hi = direct_pckh(*args, thr - 1e-6)[1]["Mean"], direct_pckh(*args, thr + 1e-6)[1]["Mean"]
        if lo == hi:
            assert abs(got - direct_pckh(*args, thr)[1]["Mean"]) <= TOL, thr
        else:
            ties += 1
            assert lo - TOL <= got <= hi + TOL, thr
    assert ties <= 12  # 8 of the 51 thresholds hold a tie
    assert stats["n_persons"] == stats["n_paired"] == len(keep)

    # 2) all persons: == the arrays with the zeroed coordinates taken from detections.mat's structs
    repaired = np.where(zeroed, struct_gt, gt)
    full = our_pckh()["pckh"]
    for thr in (0.5, 0.1):
        _, table = direct_pckh(pred, repaired, missing, headboxes, names, thr)
        assert_table(full[f"PCKh@{thr:g}"], table)
    assert full["n_persons"] == n and full["n_paired"] == n
    # the arrays as shipped flatter these predictions a little (zeroed truth meets zeroed guess)
    _, shipped = direct_pckh(pred, gt, missing, headboxes, names, 0.5)
    assert shipped["Mean"] >= full["PCKh@0.5"]["Mean"]


# ---- pairing ------------------------------------------------------------------------------------
def test_oks_matrix_formula_and_greedy_pairing():
    from pifhands.evaluation.matching import greedy_pairs, oks_matrix

    gt_xy = np.array([[[0.0, 0.0], [10.0, 0.0]], [[100.0, 0.0], [110.0, 0.0]]])
    lab = np.array([[True, True], [True, False]])
    area = np.array([100.0, 400.0])
    sig = np.array([0.1, 0.2])
    pred = np.array([[[3.0, 4.0], [10.0, 0.0]], [[100.0, 2.0], [0.0, 0.0]]])
    used = np.array([[True, True], [True, False]])
    oks = oks_matrix(gt_xy, lab, area, pred, used, sig)
    want00 = (math.exp(-25.0 / (2 * 100 * 0.2 ** 2)) + 1.0) / 2
    want11 = math.exp(-4.0 / (2 * 400 * 0.2 ** 2))
    assert oks[0, 0] == pytest.approx(want00) and oks[1, 1] == pytest.approx(want11)
    assert oks[1, 0] == pytest.approx(0.0, abs=1e-12)

    # the higher score picks first, its best partner; the other takes what is left
    m = np.array([[0.9, 0.6], [0.8, 0.0], [0.0, 0.0]])
    result = greedy_pairs(m, scores=[0.3, 0.9, 0.5])
    assert result.pairs == [(1, 0, 0.8), (0, 1, 0.6)]
    assert result.unpaired_pred == [2] and result.unpaired_gt == []
    assert greedy_pairs(m, scores=[0.3, 0.9, 0.5], min_oks=0.7).pairs == [(1, 0, 0.8)]
    crowd = greedy_pairs(m, scores=[1, 1, 1], gt_excluded=np.array([True, False]))
    assert crowd.pairs == [(0, 1, 0.6)] and crowd.unpaired_gt == []


# ---- hand metrics on hand-made instances --------------------------------------------------------
def _hand(center, size=60.0, **kw):
    from tests.helpers import posed_instance

    a = posed_instance("hand", center, size)
    for k, v in kw.items():
        setattr(a, k, v)
    return a


def test_unpaired_hand_is_missed_at_every_threshold():
    from pifhands.evaluation.pck import hand_metrics

    g1, g2 = _hand((80, 80)), _hand((300, 200))
    s = Sample(1, "", 400, 300, "hand", annotations=[g1, g2])
    pred = g1.copy()
    h = hand_metrics([s], {1: [pred]}, "hand", normaliser="box")["hand"]
    assert h["n_hands"] == 2 and h["n_paired"] == 1 and h["n_missed"] == 1
    assert all(v == pytest.approx(0.5) for v in h["curve"]["PCK"])
    assert h["EPE"] == 0.0 and h["AUC"] == pytest.approx(0.5) and h["n_epe_keypoints"] == 21


def test_epe_auc_and_normalisers():
    from pifhands.evaluation.pck import hand_metrics

    g = _hand((100, 100), bbox=np.array([70.0, 70.0, 100.0, 50.0]), extra={"head_size": 40.0})
    s = Sample(1, "", 300, 300, "hand", annotations=[g])
    p = g.copy()
    p.keypoints[:, 0] += 3.0  # 3 px everywhere
    box = hand_metrics([s], {1: [p]}, "hand", normaliser="box")["hand"]
    assert box["EPE"] == pytest.approx(3.0)
    assert box["AUC"] == pytest.approx(18 / 20)  # thresholds 3.0, 4.5, ..., 28.5 px hold it
    p2 = g.copy()
    p2.keypoints[:, 0] += 15.0
    box = hand_metrics([s], {1: [p2]}, "hand", normaliser="box")["hand"]  # norm = 100 px
    assert box["PCK@0.1"] == 0.0 and box["PCK@0.2"] == 1.0
    head = hand_metrics([s], {1: [p2]}, "hand", normaliser="head")["hand"]  # norm = 40 px
    assert head["PCK@0.2"] == 0.0 and head["PCK@0.5"] == 1.0
    # a joint without confidence is not predicted: missed, and outside EPE
    p3 = g.copy()
    p3.keypoints[:, 2] = 1.0
    p3.keypoints[:5, 2] = 0.0
    h = hand_metrics([s], {1: [p3]}, "hand", normaliser="box")["hand"]
    assert h["PCK@0.2"] == pytest.approx(16 / 21) and h["n_epe_keypoints"] == 16
    # no confidences at all (a results file without joint scores): positions count
    p4 = g.copy()
    p4.keypoints[:, 2] = 0.0
    assert hand_metrics([s], {1: [p4]}, "hand", normaliser="box")["hand"]["PCK@0.05"] == 1.0


def test_hand_body_nzl_hands_are_paired_per_hand():
    from pifhands.evaluation.pck import hand_metrics
    from tests.helpers import posed_instance

    person = posed_instance("hand-body-nzl", (200, 150), 200.0)
    only_right = person.copy()
    only_right.keypoints[1:21] = 0.0  # left hand not annotated: only the (body) wrist stays
    s = Sample(1, "", 400, 300, "hand-body-nzl", annotations=[only_right])
    right_hand = person.copy()
    right_hand.keypoints[:21] = 0.0
    right_hand.keypoints[42:] = 0.0  # a prediction of a lone right hand
    m = hand_metrics([s], {1: [right_hand]}, "hand-body-nzl", normaliser="box")
    assert set(m) == {"right_hand"}  # a wrist alone is no hand
    assert m["right_hand"]["n_paired"] == 1 and m["right_hand"]["PCK@0.05"] == 1.0


# ---- report, JSON, plots, command ----------------------------------------------------------------
def _mpii_sample():
    from tests.helpers import posed_instance

    gts = [posed_instance("body-mpii", (100 + 150 * i, 150), 180.0) for i in range(2)]
    for a in gts:
        a.extra["head_size"] = 30.0
    return Sample(1, "", 400, 300, "body-mpii", annotations=gts)


def test_score_predictions_report_json_and_plots(tmp_path):
    from pifhands.evaluation.report import format_report, save_plots, score_predictions, write_stats

    s = _mpii_sample()
    pred = s.annotations[0].copy()
    pred.keypoints[:, 0] += 5.0
    stats = score_predictions([s], {1: [pred]}, "body-mpii", "mpii", timings={"network_ms_per_image": 12.5})
    assert stats["plan"]["pckh"] and not stats["plan"]["hands"]
    assert stats["pckh"]["PCKh@0.5"]["Mean"] == pytest.approx(0.5)  # one person found, one missed
    assert stats["pckh"]["n_paired"] == 1 and stats["timing"] == {"network_ms_per_image": 12.5}
    assert 0.0 < stats["oks"]["all"]["AP"] <= 1.0
    text = format_report(stats)
    assert "PCKh@0.5" in text and "Shoulder" in text
    path = write_stats(tmp_path / "stats.json", stats)
    assert json.loads(path.read_text())["pckh"]["per_joint@0.5"]["head_top"] == 0.5
    files = save_plots(stats, tmp_path / "plots")
    assert len(files) == 2
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_metric_plan_per_dataset():
    from pifhands.evaluation.report import metric_plan

    assert metric_plan("mpii-nzl", "hand-body-nzl")["hand_normaliser"] == "head"
    assert metric_plan("panoptic", "hand")["hand_normaliser"] == "box"
    assert metric_plan("coco-wholebody", "hand-body-nzl")["oks_parts"] == ["left_hand", "right_hand", "body"]
    plan = metric_plan("mpii", "body-mpii")
    assert plan["pckh"] and plan["hands"] == []


def test_eval_command_reports_the_metric_set(tmp_path):
    from pifhands.cli.main import main

    out = tmp_path / "stats.json"
    assert main(["eval", "--oracle", "--model", "hand", "--images", "3", "--output", str(out),
                 "--plots", str(tmp_path / "plots")]) == 0
    stats = json.loads(out.read_text())
    metrics = stats["metrics"]
    assert metrics["oks"]["all"]["AP"] == pytest.approx(stats["AP"])
    assert metrics["hands"]["hand"]["n_hands"] > 0 and metrics["timing"]["decoder_ms_per_image"] >= 0
    assert (tmp_path / "plots" / "hand_pck_curve.png").is_file()


def test_collect_errors_reports_a_subset_paired_among_all_instances():
    """`report` keeps rows for some ground truths only; the pairing still sees every instance."""
    from dataclasses import replace

    from pifhands.synthetic import scene as synthetic
    from pifhands.evaluation.pck import collect_errors, hand_summary

    samples = [s for _, s in synthetic.iter_samples("bench", "val", 4, "hand")]
    def is_right(a):
        return a.extra.get("side") == "right"
    n_right = sum(is_right(a) for s in samples for a in s.annotations)
    perfect = {s.image_id: [replace(a, score=1.0) for a in s.annotations] for s in samples}
    errors = collect_errors(samples, perfect, "hand", normaliser="box", report=is_right)
    assert errors.n_instances == n_right > 0
    assert hand_summary(errors, "box")["PCK@0.2"] == 1.0
    # against right hands alone, equal-score left-hand predictions take right hands' places
    alone = [replace(s, annotations=[a for a in s.annotations if is_right(a)]) for s in samples]
    assert hand_summary(collect_errors(alone, perfect, "hand", normaliser="box"), "box")["PCK@0.2"] < 1.0
    lefts = {k: [a for a in v if not is_right(a)] for k, v in perfect.items()}
    assert hand_summary(collect_errors(samples, lefts, "hand", normaliser="box", report=is_right),
                        "box")["PCK@0.2"] < 0.1
