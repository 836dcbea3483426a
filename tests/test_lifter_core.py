"""The learned lifter: graph from bones, a short training that learns, the self-describing file, records."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from pifhands.errors import UserError
from pifhands.lifter.checkpoint import LifterBundle, load_lifter, lift_hands, save_lifter
from pifhands.lifter.features import HandIndex, input_features, targets
from pifhands.lifter.graph import adjacency, normalised_adjacency
from pifhands.lifter.network import LifterConfig, create_lifter
from pifhands.lifter.results import lift_record
from pifhands.lifter.synth import SynthConfig, sample_hands
from pifhands.skeletons.anatomy import chirality, hand_order
from pifhands.lifter.train import TrainConfig, train_lifter
from pifhands.skeletons import get_model


def test_adjacency_is_the_bones():
    km = get_model("hand")
    a = adjacency(km)
    assert a.shape == (21, 21) and np.array_equal(a, a.T) and a.sum() == 2 * km.n_bones
    for i, j in km.bones:
        assert a[i, j] == 1.0
    assert a[km.index("wrist")].sum() == 5 and a[km.index("index4")].sum() == 1
    assert a[km.index("thumb4"), km.index("index4")] == 0.0
    n = normalised_adjacency(a)
    deg = a.sum(1) + 1
    i, j = km.index("wrist"), km.index("middle1")
    assert n[i, j] == pytest.approx(1 / np.sqrt(deg[i] * deg[j])) and n[i, i] == pytest.approx(1 / deg[i])
    body = adjacency(get_model("body-mpii"))  # any model's bones, not a hand table
    assert body.shape == (16, 16) and body.sum() == 2 * get_model("body-mpii").n_bones


def test_features_and_targets_are_invariant_to_scale_and_shift():
    h = sample_hands(8, 3)
    idx = HandIndex.of(get_model("hand"))
    x = input_features(h["uv"], h["present"], h["side"], idx)
    x2 = input_features(3.0 * h["uv"] + 40.0, h["present"], h["side"], idx)
    assert np.allclose(x, x2, atol=1e-5)
    assert np.array_equal(x[:, 0, 3], h["side"].astype(np.float32))
    y = targets(h["joints_mm"], idx)
    assert np.allclose(np.linalg.norm(y[:, 9] - y[:, 0], axis=-1), 1.0, atol=1e-5)
    assert np.allclose(0.5 * (y[:, 0] + y[:, 9]), 0.0, atol=1e-6)


def test_synthetic_hands_within_the_ranges_and_chirality():
    cfg = SynthConfig()
    h = sample_hands(400, 11, cfg)
    assert set(np.unique(h["side"])) == {-1.0, 1.0}
    assert np.all((h["hand_length_mm"] >= 160) & (h["hand_length_mm"] <= 210))
    assert np.all((h["intrinsics"][:, 0] >= 250) & (h["intrinsics"][:, 0] <= 1500))
    root_z = 0.5 * (h["joints_mm"][:, 0, 2] + h["joints_mm"][:, 9, 2])
    assert np.all((root_z >= 250) & (root_z <= 1200)) and np.all(h["joints_mm"][..., 2] > 0)
    # +1 on every right hand, -1 on every left one, as on the real datasets (test_lifter_fixtures)
    assert np.array_equal(chirality(h["joints_mm"], hand_order()), h["side"])
    # the 2D is the projection of the 3D (before the noise)
    f = h["intrinsics"][:, 0][:, None]
    assert np.allclose(h["uv_clean"], f[..., None] * h["joints_mm"][..., :2] / h["joints_mm"][..., 2:3])


def test_a_short_training_learns_and_the_file_round_trips(tmp_path):
    torch.set_num_threads(1)
    result = train_lifter(LifterConfig(hidden=16, blocks=1),
                          TrainConfig(batch_size=64, pool=300, val_hands=200, minutes=0, max_steps=60, eval_every=10))
    first, last = result.history[0]["val_mpjpe_mm"], result.history[-1]["val_mpjpe_mm"]
    assert result.steps == 60 and last < 0.85 * first, (first, last)
    path = tmp_path / "lifter.pt"
    save_lifter(result.bundle, path)
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "pifhands-lifter" and raw["meta"]["name"] == "lifter-graph" and raw["format_version"] == 2
    assert raw["meta"]["skeleton"]["name"] == "hand" and raw["meta"]["lifter"]["hidden"] == 16
    bundle = load_lifter(path)
    h = sample_hands(5, 99)
    a = lift_hands(result.bundle, h["uv"], h["present"], h["side"])
    b = lift_hands(bundle, h["uv"], h["present"], h["side"])
    assert np.allclose(a, b) and np.isfinite(a).all()
    # palm-centred at the assumed hand length
    assert np.allclose(0.5 * (b[:, 0] + b[:, 9]), 0.0, atol=1.0)
    # a record of a two-handed model: each hand lifted, its side from the part name, the arms null
    km = get_model("hand-body-nzl")
    kp = np.zeros((km.n_keypoints, 3))
    for side, hand in (("left", 0), ("right", 1)):
        for j, name in enumerate(get_model("hand").keypoints):
            kp[km.index(f"{side}_{name}")] = [*h["uv"][hand, j], 0.9]
    record = {"model": km.name, "annotations": [{"keypoints": kp.reshape(-1).tolist(), "score": 0.8}]}
    out = lift_record(record, bundle)["annotations"][0]
    k3 = np.array([np.nan if v is None else v for v in out["keypoints_3d"]]).reshape(-1, 3)
    assert np.isfinite(k3[km.index("left_wrist")]).all() and np.isnan(k3[km.index("left_elbow")]).all()
    left = lift_hands(bundle, h["uv"][:1], h["present"][:1] | True, [-1.0])[0]
    assert np.allclose(k3[[km.index(f"left_{n}") for n in get_model("hand").keypoints]], left, atol=1e-4)
    assert out["keypoints_3d_hand_length_mm"] == 185.0


def test_a_file_that_is_no_lifter_is_a_user_error(tmp_path):
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {}}, other)
    with pytest.raises(UserError, match="not a pifhands lifter"):
        load_lifter(other)
    with pytest.raises(UserError, match="does not exist"):
        load_lifter(tmp_path / "missing.pt")


def test_graph_options_per_joint_weights_and_refinement_round_trip(tmp_path):
    """Per-joint weight matrices and the final correction: they build, learn a little, save and load;
    the correction starts at zero (the network starts as the plain graph network)."""
    torch.set_num_threads(1)
    a = normalised_adjacency(adjacency(get_model("hand")))
    x = torch.from_numpy(input_features(*(sample_hands(4, 5)[k] for k in ("uv", "present", "side")),
                                        HandIndex.of(get_model("hand"))))
    torch.manual_seed(0)
    plain = create_lifter(LifterConfig(hidden=8, blocks=1), a)
    torch.manual_seed(0)
    refined = create_lifter(LifterConfig(hidden=8, blocks=1, refine=True), a)
    with torch.no_grad():
        assert torch.allclose(plain(x), refined(x))
    jw = create_lifter(LifterConfig(hidden=8, blocks=1, joint_weights=True), a)
    assert jw.inp.weight.shape == (21, 4, 8) and jw.inp.modulation is None
    result = train_lifter(LifterConfig(hidden=8, blocks=1, joint_weights=True, refine=True),
                          TrainConfig(batch_size=32, pool=100, val_hands=50, minutes=0, max_steps=5, eval_every=5))
    save_lifter(result.bundle, tmp_path / "l.pt")
    bundle = load_lifter(tmp_path / "l.pt")
    assert bundle.lifter.joint_weights and bundle.lifter.refine
    h = sample_hands(3, 8)
    assert np.allclose(lift_hands(bundle, h["uv"], h["present"], h["side"]),
                       lift_hands(result.bundle, h["uv"], h["present"], h["side"]), atol=1e-5)


def test_lifter_files_without_the_newer_settings_load_and_unknown_ones_are_refused(tmp_path):
    torch.set_num_threads(1)
    a = normalised_adjacency(adjacency(get_model("hand")))
    net = create_lifter(LifterConfig(hidden=8, blocks=1), a)
    old = {k: v for k, v in LifterConfig(hidden=8, blocks=1).to_dict().items()
           if k not in ("joint_weights", "refine")}  # the settings of a file written before they existed
    bundle = LifterBundle(LifterConfig.from_dict(old), get_model("hand"), net.state_dict())
    assert not bundle.lifter.joint_weights and not bundle.lifter.refine
    bundle.network()  # the old state dict fits the network those defaults build
    raw = bundle.to_dict()
    raw["meta"]["lifter"]["wings"] = 2
    torch.save(raw, tmp_path / "new.pt")
    with pytest.raises(UserError, match="wings are unknown to this pifhands"):
        load_lifter(tmp_path / "new.pt")
