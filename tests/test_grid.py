"""The field cache, the threshold grid (sharing decodings, metrics, recommendation, recipe writing)
and the grid / scan-scale commands."""
from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pifhands.cli.main import main
from pifhands.synthetic import scene as synthetic
from pifhands.annotations.sample import Annotation, Sample
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
from pifhands.evaluation import grid as G
from pifhands.evaluation.fieldcache import (FieldCache, decode_entry, fill_from_oracle,
                                            fill_from_predictor, pack_fields, unpack_fields)
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.inference.predictor import Predictor
from pifhands.skeletons import get_model
from pifhands.training.recipe_writer import write_recipe_decoder
from pifhands.viz.heatmaps import HEATMAP_METRICS
from tests.helpers import posed_instance

ROOT = Path(__file__).resolve().parents[1]
#: small scenes keep the tests light (the synthetic world draws hands of 20-213 px)
SMALL = replace(synthetic.PRESETS["bench"], width=161, height=129, people=(1, 2))
LOW = {"seed_threshold": 0.005, "instance_threshold": 0.0, "keypoint_threshold": 0.0, "cif_threshold": 0.005}


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return create_network("hand", backbone="compact-tiny").eval()


@pytest.fixture(scope="module")
def pairs():
    return list(synthetic.iter_samples(SMALL, "val", 3, "hand"))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, net) -> Path:
    p = tmp_path_factory.mktemp("grid_ck") / "model.pt"
    save_checkpoint(p, net, {"model": "hand", "augment": {"base_scale": 0.5},
                             "decoder": {"default": dict(LOW)}})
    return p


def degraded_cache(samples, jitter=1.0, dim=0.05):
    cache = FieldCache("hand", 8)
    fill_from_oracle(cache, samples, noise=0.3, jitter=jitter, dim=dim)
    return cache


# ---- field cache ---------------------------------------------------------------------------------
def test_half_precision_keeps_positions_to_a_hundredth_of_a_pixel():
    rng = np.random.default_rng(0)
    gh, gw = 41, 81
    gy, gx = np.mgrid[0:gh, 0:gw] * 8.0
    cif = np.empty((3, 5, gh, gw), np.float32)
    cif[:, 0] = rng.random((3, gh, gw))
    cif[:, 1] = gx + rng.normal(0, 3, (3, gh, gw))  # absolute positions up to 640 px
    cif[:, 2] = gy + rng.normal(0, 3, (3, gh, gw))
    cif[:, 3:] = rng.uniform(1, 40, (3, 2, gh, gw))
    caf = np.empty((2, 9, gh, gw), np.float32)
    caf[:, 0] = rng.random((2, gh, gw))
    for c in (1, 3):
        caf[:, c] = gx + rng.normal(0, 5, (2, gh, gw))
        caf[:, c + 1] = gy + rng.normal(0, 5, (2, gh, gw))
    caf[:, 5:] = rng.uniform(1, 40, (2, 4, gh, gw))
    packed = pack_fields(cif, caf, 8)
    assert packed.dtype == np.float16 and packed.shape == (3 * 5 + 2 * 9, gh, gw)
    c2, a2 = unpack_fields(packed, 3, 2, 8)
    assert np.abs(c2[:, 1:3] - cif[:, 1:3]).max() < 0.01 and np.abs(a2[:, 1:5] - caf[:, 1:5]).max() < 0.02
    assert np.abs(c2[:, 0] - cif[:, 0]).max() < 5e-4
    assert np.allclose(c2[:, 3:], cif[:, 3:], rtol=1e-3)
    c3, a3 = unpack_fields(pack_fields(cif, caf, 8, np.float32), 3, 2, 8)
    assert np.abs(c3 - cif).max() < 1e-3 and np.abs(a3 - caf).max() < 1e-3


def test_cache_spills_to_disk_and_reuses_a_folder(tmp_path, pairs):
    samples = [s for _, s in pairs]
    mem = FieldCache("hand", 8)
    fill_from_oracle(mem, samples)
    assert mem.disk_entries == 0 and mem.memory_bytes > 0
    spill = FieldCache("hand", 8, memory_limit=0)
    fill_from_oracle(spill, samples)
    assert spill.disk_entries == len(samples) and spill.memory_bytes == 0
    folder = spill.directory
    assert isinstance(spill.packed(samples[0].image_id), np.memmap)
    for s in samples:
        for x, y in zip(mem.get(s.image_id), spill.get(s.image_id)):
            assert np.array_equal(x, y)
    spill.close()
    assert not folder.exists()  # a temporary folder goes away
    fp = {"checkpoint": "x.pt", "size": 1}
    kept = FieldCache("hand", 8, directory=tmp_path / "fields", fingerprint=fp)
    fill_from_oracle(kept, samples)
    kept.close()
    again = FieldCache("hand", 8, directory=tmp_path / "fields", fingerprint=fp)
    assert again.reused == len(samples) and np.array_equal(again.get(samples[1].image_id)[0],
                                                           mem.get(samples[1].image_id)[0])
    other = FieldCache("hand", 8, directory=tmp_path / "fields", fingerprint={**fp, "size": 2})
    assert len(other) == 0 and not list((tmp_path / "fields").glob("*.npy"))


def test_cached_decoding_equals_the_predictor(net, pairs):
    predictor = Predictor(net, decoder=LOW, scale=0.6)
    cache = FieldCache("hand", 8, dtype=np.float32)
    fill_from_predictor(cache, predictor, pairs[:2])
    decoder = CompositeFieldDecoder(predictor.model, 8, predictor.decoder_config)
    for image, s in pairs[:2]:
        direct = predictor.predict_arrays([image])[0].annotations
        cached = decode_entry(cache, s.image_id, decoder)
        assert len(direct) == len(cached) > 0
        for a, b in zip(direct, cached):
            assert np.array_equal(a.keypoints, b.keypoints) and a.score == b.score


def _same(a_list, b_list):
    assert len(a_list) == len(b_list)
    for a, b in zip(a_list, b_list):
        assert np.allclose(a.keypoints, b.keypoints, rtol=0, atol=1e-9) and abs(a.score - b.score) < 1e-9


def test_shared_decoding_equals_decoding_each_combination(pairs):
    samples = [s for _, s in pairs]
    cache = degraded_cache(samples)
    changed = 0
    for s_thr in (0.01, 0.2):
        shared = CompositeFieldDecoder("hand", 8, DecoderConfig(seed_threshold=s_thr, instance_threshold=0.0,
                                                                 keypoint_threshold=0.0))
        for key in cache.keys():
            base = decode_entry(cache, key, shared)
            for i in (0.001, 0.05, 0.2):
                for k in (0.0, 0.1, 0.3):
                    direct = CompositeFieldDecoder("hand", 8, DecoderConfig(seed_threshold=s_thr, instance_threshold=i,
                                                                             keypoint_threshold=k))
                    derived = G.derive(base, i, k, "hand")
                    _same(derived, decode_entry(cache, key, direct))
                    changed += len(derived) != len(base) or any(a.score != b.score for a, b in zip(derived, base))
    assert changed > 0  # the thresholds did drop instances and change scores


def test_grid_shares_decodings_and_matches_the_exact_grid(net, pairs):
    spec = G.GridSpec((0.005, 0.02), (0.0, 0.01, 0.05), (0.0, 0.02))
    # a random network: 100 weak instances per image, so the max_instances cap is hit
    cache = FieldCache("hand", 8, dtype=np.float32)
    fill_from_predictor(cache, Predictor(net, decoder=LOW, scale=0.5), pairs[:2])
    base = DecoderConfig(cif_threshold=0.005)
    for c, samples in ((cache, [s for _, s in pairs[:2]]),
                       (degraded_cache([s for _, s in pairs]), [s for _, s in pairs])):
        shared, exact = G.run_grid(c, samples, spec, base), G.run_grid(c, samples, spec, base, exact=True)
        assert exact["decodings"] == len(spec) * len(samples) > shared["decodings"]
        keys = ("AP", "AR", "duplicate_rate", "miss_rate", "n_predictions", "n_duplicates", "n_missed")
        for a, b in zip(shared["rows"], exact["rows"]):
            assert {k: a[k] for k in keys} == {k: b[k] for k in keys}


# ---- metrics and rules -------------------------------------------------------------------------------
def test_duplicates_and_misses_on_hand_built_predictions():
    g1 = posed_instance("hand", (60, 60), 50)
    g2 = posed_instance("hand", (200, 60), 50)
    g3 = posed_instance("hand", (60, 200), 50)
    sample = Sample(1, "a.jpg", 300, 300, "hand", [g1, g2, g3])

    def pred(gt, shift, score):
        kps = gt.keypoints.copy()
        kps[:, 0] += shift
        kps[:, 2] = 0.9
        return Annotation("hand", kps, score=score)

    predictions = {1: [pred(g1, 0.0, 0.9),    # matches g1
                       pred(g1, 0.5, 0.8),    # the same hand again: a duplicate
                       pred(g2, 0.3, 0.7),    # matches g2
                       pred(g2, 40.0, 0.6),   # far from everything: a false positive
                       pred(g1, 1.0, 0.5)]}   # another duplicate; g3 is missed
    c = G.match_counts([sample], predictions, "hand")
    assert (c["n_predictions"], c["n_true_positives"], c["n_duplicates"], c["n_false_positives"]) == (5, 2, 2, 1)
    assert (c["n_gt"], c["n_missed"]) == (3, 1)
    assert c["duplicate_rate"] == pytest.approx(2 / 5) and c["miss_rate"] == pytest.approx(1 / 3)
    # a duplicate that scores higher than the true match takes the match; the count stays
    predictions[1][1].score = 0.95
    assert G.match_counts([sample], predictions, "hand")["n_duplicates"] == 2


def test_recommendation_prefers_higher_thresholds_among_ties():
    rows = [{"seed_threshold": s, "instance_threshold": i, "keypoint_threshold": 0.1, "AP": ap}
            for s, i, ap in ((0.01, 0.01, 0.5), (0.1, 0.01, 0.6), (0.1, 0.2, 0.5995), (0.2, 0.001, 0.6),
                             (0.2, 0.2, 0.55))]
    best = G.recommend(rows)
    assert (best["seed_threshold"], best["instance_threshold"]) == (0.2, 0.001)
    assert (G.recommend(rows, tolerance=0.001)["instance_threshold"]) == 0.001
    assert G.recommend(rows, tolerance=0.06)["instance_threshold"] == 0.2  # 0.55 ties then, at the highest
    assert "highest AP" in G.recommendation_rule()


def test_grid_shows_the_threshold_tradeoff_on_imperfect_fields():
    """Blurred positions make extra instances on the same hand (duplicates) that only low instance
    thresholds keep; dimmed images lose their hands at high thresholds (misses)."""
    samples = [s for _, s in synthetic.iter_samples(replace(synthetic.PRESETS["bench"], width=257, height=257),
                                                    "val", 6, "hand")]
    cache = degraded_cache(samples)
    spec = G.GridSpec((0.001, 0.2), (0.001, 0.01, 0.1, 0.2), (0.15,))
    rows = G.run_grid(cache, samples, spec, DecoderConfig())["rows"]
    t = G.tradeoff_summary(rows)
    assert t["lowest"]["duplicate_rate"] > t["highest"]["duplicate_rate"]
    assert t["highest"]["miss_rate"] > t["lowest"]["miss_rate"]
    by_inst = {r["instance_threshold"]: r for r in rows if r["seed_threshold"] == 0.2}
    dups = [by_inst[i]["duplicate_rate"] for i in (0.001, 0.01, 0.1, 0.2)]
    misses = [by_inst[i]["miss_rate"] for i in (0.001, 0.01, 0.1, 0.2)]
    assert dups[0] > 0 and dups[-1] == 0
    assert misses == sorted(misses) and misses[-1] > misses[0]


# ---- recipes -------------------------------------------------------------------------------------------
def test_write_config_changes_only_the_dataset_entry(tmp_path):
    path = tmp_path / "hand.json"
    shutil.copy(ROOT / "configs" / "hand.json", path)
    before_text = path.read_text()
    before = json.loads(before_text)
    settings = {"seed_threshold": 0.01, "instance_threshold": 0.1, "keypoint_threshold": 0.15}
    write_recipe_decoder(path, "synthetic", settings)
    after_text = path.read_text()
    after = json.loads(after_text)
    expected = json.loads(before_text)
    expected["decoder"].setdefault("synthetic", {}).update(settings)
    assert after == expected
    changed = [(a, b) for a, b in zip(before_text.splitlines(), after_text.splitlines()) if a != b]
    assert len(before_text.splitlines()) == len(after_text.splitlines()) and len(changed) == 1
    assert '"synthetic"' in changed[0][1]
    # a dataset without an entry is added, keeping every other line
    write_recipe_decoder(path, "onehand10k", {"seed_threshold": 0.2})
    lines = path.read_text().splitlines()
    assert json.loads(path.read_text())["decoder"]["onehand10k"] == {"seed_threshold": 0.2}
    new_line = [n for n, ln in enumerate(lines) if "onehand10k" in ln]
    assert len(new_line) == 1 and len(lines) == len(after_text.splitlines()) + 1
    old_lines = after_text.splitlines()
    old_lines[new_line[0] - 1] += ","  # the entry before it gains a comma
    assert lines[:new_line[0]] + lines[new_line[0] + 1:] == old_lines
    assert lines[new_line[0]].startswith(" " * (len(old_lines[new_line[0] - 1]) -
                                                len(old_lines[new_line[0] - 1].lstrip())))
    assert json.loads(path.read_text())["decoder"]["default"] == before["decoder"]["default"]
    # no decoder section at all; an empty one
    for text in ('{"model": "hand"}\n', '{"model": "hand", "decoder": {}}'):
        path.write_text(text)
        write_recipe_decoder(path, "synthetic", settings)
        assert json.loads(path.read_text()) == {"model": "hand", "decoder": {"synthetic": settings}}
    assert not list(tmp_path.glob(".*.tmp"))


# ---- commands --------------------------------------------------------------------------------------------
def test_grid_command_end_to_end(tmp_path, checkpoint, capsys):
    out = tmp_path / "grid"
    rc = main(["grid", "--checkpoint", str(checkpoint), "--dataset", "synthetic", "--images", "2",
               "--long-edge", "97", "--seed-threshold", "0.005", "0.05", "--instance-threshold", "0.001", "0.1",
               "--cif-threshold", "0.005", "--out", str(out), "--no-progress",
               "--cache-dir", str(tmp_path / "cache")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "ratio" in text and "recommended" in text and "one plain evaluation" in text
    result = json.loads((out / "grid.json").read_text())
    assert len(result["rows"]) == 4 and result["timing"]["grid_over_evaluation"] > 0
    assert {"AP", "AR", "duplicate_rate", "miss_rate"} <= set(result["rows"][0])
    header = (out / "grid.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["seed_threshold", "instance_threshold", "keypoint_threshold"]
    for metric in HEATMAP_METRICS:
        assert (out / f"grid_{metric}.png").stat().st_size > 1000
    # the untrained network finds nothing: no recommendation (--write-config: tests/test_grid_nothing_found.py)
    assert result["recommended"] is None and all(r["AP"] == 0 for r in result["rows"])
    assert (tmp_path / "cache" / "manifest.json").is_file()
    # a second run reuses the cached fields
    rc = main(["grid", "--checkpoint", str(checkpoint), "--images", "2", "--long-edge", "97",
               "--seed-threshold", "0.05", "--cif-threshold", "0.005", "--out", str(out), "--no-progress",
               "--no-baseline", "--cache-dir", str(tmp_path / "cache")])
    assert rc == 0
    assert json.loads((out / "grid.json").read_text())["field_cache"]["reused"] == 2


def test_grid_command_refuses_bad_input(capsys, checkpoint):
    assert main(["grid", "--dataset", "synthetic"]) == 2
    assert "--checkpoint" in capsys.readouterr().err
    assert main(["grid", "--checkpoint", str(checkpoint), "--dataset", "mpii-nzl"]) == 2
    assert "--annotations" in capsys.readouterr().err


def test_scan_scale_command(tmp_path, checkpoint):
    out = tmp_path / "scale"
    rc = main(["scan-scale", "--checkpoint", str(checkpoint), "--images", "2", "--long-edge", "65", "97",
               "--seed-threshold", "0.005", "--cif-threshold", "0.005", "--out", str(out), "--no-progress"])
    assert rc == 0
    result = json.loads((out / "scale.json").read_text())
    assert [r["long_edge"] for r in result["results"]] == [65, 97]
    assert result["bins"] == ["<24", "24-32", "32-48", "48-96", ">=96"]
    assert (out / "scale.png").stat().st_size > 1000


def test_ap_by_size_agrees_with_evaluate_oks():
    from pifhands.evaluation.coco import evaluate_oks, oks_area
    from pifhands.evaluation.scale_scan import ap_by_size

    rng = np.random.default_rng(1)
    samples, predictions = [], {}
    for n, size in enumerate((16, 28, 40, 70, 120, 30)):
        gt = posed_instance("hand", (150, 150), size)
        samples.append(Sample(n + 1, f"{n}.jpg", 300, 300, "hand", [gt]))
        kps = gt.keypoints.copy()
        kps[:, :2] += rng.normal(0, 0.04 * size, (21, 2))
        kps[:, 2] = 0.8
        predictions[n + 1] = [Annotation("hand", kps, score=0.5 + 0.05 * n)]
    factors = {1: 2.0, 3: 0.5}
    expected = evaluate_oks(samples, predictions, "hand")["AP"]
    got = ap_by_size(samples, predictions, "hand", factors=factors)
    assert got["all"]["AP"] == pytest.approx(expected, abs=1e-12)  # OKS does not change under scaling
    # the bins hold the hands by their size at the network input: sqrt(OKS area) times the factor
    sizes = [np.sqrt(oks_area(s.annotations[0], "hand")) * factors.get(s.image_id, 1.0) for s in samples]
    edges = [0, 24, 32, 48, 96, np.inf]
    counts = [sum(1 for v in sizes if lo <= v < hi) for lo, hi in zip(edges[:-1], edges[1:])]
    assert [got[label]["n_gt"] for label in ("<24", "24-32", "32-48", "48-96", ">=96")] == counts
    assert sum(counts) == 6 and max(counts) < 6
    # one bin per hand: each bin's AP is that hand's own AP
    for s, v in zip(samples, sizes):
        label = next(lab for lab, lo, hi in zip(("<24", "24-32", "32-48", "48-96", ">=96"), edges[:-1], edges[1:])
                     if lo <= v < hi)
        if got[label]["n_gt"] == 1:
            alone = evaluate_oks([s], {s.image_id: predictions[s.image_id]}, "hand")["AP"]
            assert got[label]["AP"] == pytest.approx(alone, abs=1e-12)


def test_shared_grid_matches_the_exact_grid_where_the_cap_cuts_fragments():
    """Five fragments of one wristless hand and a cap of two instances: fragment merging takes part
    among the two strongest in a direct decoding, and so it must in the shared one."""
    gt = posed_instance("hand", (120, 120), 90)
    for name in ("wrist", "middle1", "middle2", "middle3"):
        gt.keypoints[get_model("hand").index(name), 2] = 0.0
    samples = [Sample(1, "x.png", 241, 241, "hand", [gt])]
    cache = FieldCache("hand", 8, dtype=np.float32)
    fill_from_oracle(cache, samples)
    spec = G.GridSpec((0.1, 0.3), (0.0, 0.05), (0.0,))
    for m in (2, 3):
        base = DecoderConfig(max_instances=m)
        shared, exact = G.run_grid(cache, samples, spec, base), G.run_grid(cache, samples, spec, base, exact=True)
        keys = ("AP", "AR", "n_predictions", "n_duplicates", "n_missed")
        for a, b in zip(shared["rows"], exact["rows"]):
            assert {k: a[k] for k in keys} == {k: b[k] for k in keys}
