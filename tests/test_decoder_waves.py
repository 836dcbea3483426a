"""Growth in waves (vectorised, for crowds) and compiled growth (Numba) give what one-by-one growth
gives; the vectorised finish steps equal their plain definitions."""
import numpy as np
import pytest

from pifhands.annotations.sample import Sample
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
from pifhands._util.arrays import row_nanmedian
from pifhands.decoder import compiled
from pifhands.decoder.growth import engine_for, grow, in_waves
from pifhands.decoder.cells import vote_map
from pifhands.decoder import scoring
from pifhands.fields.encoder import encode_sample
from pifhands.fields.oracle import targets_to_fields

from .helpers import posed_instance


def crowd(model: str, n: int, size: float, seed: int):
    rng = np.random.default_rng(seed)
    gts = [posed_instance(model, tuple(rng.uniform(60, 420, 2)), size, angle=float(rng.uniform(-1, 1)))
           for _ in range(n)]
    sample = Sample(1, "x", 481, 481, model, gts)
    return targets_to_fields(encode_sample(sample), 8, noise=1.0, rng=rng)


def assert_same_growth(a, b):
    assert len(a.instances) == len(b.instances) > 0
    assert a.seed_scores == b.seed_scores
    for (da, sa), (db, sb) in zip(a.instances, b.instances):
        np.testing.assert_array_equal(da[:, 2] > 0, db[:, 2] > 0)
        np.testing.assert_allclose(da, db, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sa, sb, rtol=0, atol=1e-9)


@pytest.mark.parametrize("model,n,size", [("hand-body-nzl", 8, 160), ("hand", 10, 60)])
def test_waves_grow_what_one_by_one_grows(model, n, size):
    """Overlapping people in noisy fields (seeds of all strengths, crowded waves): same instances."""
    cif, caf = crowd(model, n, size, seed=n)
    dec = CompositeFieldDecoder(model)
    assert in_waves(dec.skeleton, vote_map(cif, 8, dec.config)[2])
    configs = [dec.config, DecoderConfig(reverse_match=False), DecoderConfig(refine_with_cif=False, min_sigma=3.0),
               DecoderConfig(max_instances=2)]
    for config in configs if model == "hand" else configs[:1]:
        assert_same_growth(grow(cif, caf, 8, dec.skeleton, config, engine="waves"),
                           grow(cif, caf, 8, dec.skeleton, config, engine="onebyone"))


needs_numba = pytest.mark.skipif(not compiled.available(), reason="Numba not installed (or $PIFHANDS_NO_JIT set)")


@needs_numba
@pytest.mark.parametrize("model,n,size", [("hand-body-nzl", 8, 160), ("hand", 10, 60), ("body-mpii", 1, 200)])
def test_compiled_growth_grows_what_one_by_one_grows(model, n, size):
    """The same noisy crowds, and one person, under every setting that changes a growth step."""
    cif, caf = crowd(model, n, size, seed=n)
    dec = CompositeFieldDecoder(model)
    configs = [dec.config, DecoderConfig(reverse_match=False), DecoderConfig(refine_with_cif=False, min_sigma=3.0),
               DecoderConfig(max_instances=2), DecoderConfig(seed_threshold=0.05, occupancy_min_radius=12.0)]
    for config in configs:
        assert_same_growth(grow(cif, caf, 8, dec.skeleton, config, engine="compiled"),
                           grow(cif, caf, 8, dec.skeleton, config, engine="onebyone"))
    assert engine_for(dec.skeleton, vote_map(cif, 8, dec.config)[2]) == "compiled"


def test_without_numba_crowds_grow_in_waves(monkeypatch):
    """$PIFHANDS_NO_JIT (or no Numba) falls back to NumPy: waves in crowds, one by one for a few people."""
    monkeypatch.setenv(compiled.DISABLE_ENV, "1")
    compiled._kernel.cache_clear()
    try:
        assert not compiled.available()
        dec = CompositeFieldDecoder("hand")
        cif, caf = crowd("hand", 10, 60, seed=10)
        assert engine_for(dec.skeleton, vote_map(cif, 8, dec.config)[2]) == "waves"
        one = Sample(1, "x", 481, 481, "hand", [posed_instance("hand", (200.0, 200.0), 60)])
        cif1, _ = targets_to_fields(encode_sample(one), 8)
        assert engine_for(dec.skeleton, vote_map(cif1, 8, dec.config)[2]) == "onebyone"
        with pytest.raises(RuntimeError, match="Numba"):
            grow(cif, caf, 8, dec.skeleton, dec.config, engine="compiled")
        assert dec.decode(cif, caf)
    finally:
        compiled._kernel.cache_clear()


def test_waves_give_each_seed_threshold_a_prefix():
    """The wave a seed falls in differs between seed thresholds; what it grows does not."""
    cif, caf = crowd("hand", 8, 60, seed=3)
    low = CompositeFieldDecoder("hand", 8, DecoderConfig(seed_threshold=0.05))
    for engine in ("waves", "compiled") if compiled.available() else ("waves",):
        grown = grow(cif, caf, 8, low.skeleton, low.config, engine=engine)
        for t in (0.2, 0.5):
            high = grow(cif, caf, 8, low.skeleton, DecoderConfig(seed_threshold=t), engine=engine)
            n = grown.prefix(t)
            assert n == len(high.instances)
            for (da, _), (db, _) in zip(grown.instances[:n], high.instances):
                np.testing.assert_array_equal(da, db)


def test_skeleton_with_a_cycle_grows_one_by_one():
    from pifhands.skeletons import from_dict, register

    register(from_dict({"name": "loop3", "keypoints": ["a", "b", "c", "d"],
                        "bones": [["a", "b"], ["b", "c"], ["c", "a"], ["c", "d"]], "sigmas": [0.05] * 4,
                        "pose": [[0, 0], [1, 0], [1, 1], [0, 1]]}))
    dec = CompositeFieldDecoder("loop3")
    assert not dec.skeleton.is_forest
    cif = np.zeros((4, 5, 9, 9), np.float32)
    caf = np.zeros((4, 9, 9, 9), np.float32)
    for engine in ("waves", "compiled"):
        with pytest.raises(ValueError, match="cycles"):
            grow(cif, caf, 8, dec.skeleton, dec.config, engine=engine)
    assert engine_for(dec.skeleton, vote_map(cif, 8, dec.config)[2]) == "onebyone"
    assert dec.decode(cif, caf) == []


def test_row_medians_are_nanmedians():
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = rng.uniform(0.1, 3, (int(rng.integers(1, 30)), int(rng.integers(1, 20))))
        v[rng.uniform(size=v.shape) < rng.uniform()] = np.nan
        have = ~np.isnan(v).all(axis=1)
        got = row_nanmedian(v)
        assert np.isnan(got[~have]).all()
        np.testing.assert_array_equal(got[have], np.nanmedian(v[have], axis=1))


def test_keypoint_nms_in_chunks_equals_one_pass(monkeypatch):
    rng = np.random.default_rng(1)
    data = np.concatenate([rng.uniform(0, 40, (30, 21, 2)), rng.uniform(0, 1, (30, 21, 1))], axis=2)
    data[rng.uniform(size=(30, 21)) < 0.3, 2] = 0.0
    scales = rng.uniform(1, 8, (30, 21))
    one = data.copy()
    scoring.keypoint_nms(one, scales, 4.0)
    monkeypatch.setattr(scoring, "_NMS_CHUNK", 30 * 30 * 2)
    chunked = data.copy()
    scoring.keypoint_nms(chunked, scales, 4.0)
    np.testing.assert_array_equal(one, chunked)
    # the rule itself, pair by pair: a keypoint within the radius of a better instance's one goes
    expect = data.copy()
    r2 = np.maximum(scales, 4.0) ** 2
    for t in range(21):
        for j in range(30):
            if data[j, t, 2] > 0 and any(data[i, t, 2] > 0 and ((data[j, t, :2] - data[i, t, :2]) ** 2).sum() < r2[i, t]
                                         for i in range(j)):
                expect[j, t, 2] = 0.0
    np.testing.assert_array_equal(one, expect)
