"""Trainer, schedules, augmentation, resume."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from pifhands.annotations.sample import Annotation, Sample
from pifhands.training.augment import AugmentConfig, augment
from pifhands.training.datasets import EpochSampler, PoseDataset
from pifhands.skeletons import get_model
from pifhands.training import recipe as cfg
from pifhands.training.schedule import lr_factor
from pifhands.training.trainer import Trainer, TrainingDiverged, set_threads
from tests.helpers import posed_instance


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """The tiny runs here are fastest on one thread (the Trainer leaves the thread count to its caller)."""
    threads = torch.get_num_threads()
    set_threads(1)
    yield
    torch.set_num_threads(threads)


def toy_records(n: int, model: str = "hand", size: int = 97, seed: int = 0):
    """Tiny images with one drawn instance each (a stand-in for the synthetic world)."""
    rng = np.random.default_rng(seed)
    km = get_model(model)
    out = []
    for i in range(n):
        img = rng.integers(0, 60, size=(size, size, 3), dtype=np.uint8)
        ann = posed_instance(model, tuple(rng.uniform(0.35, 0.65, 2) * size), size * 0.45,
                             angle=float(rng.uniform(-0.5, 0.5)))
        for a, b in km.bones:
            pa, pb = ann.keypoints[a, :2], ann.keypoints[b, :2]
            cv2.line(img, tuple(int(v) for v in pa), tuple(int(v) for v in pb), (220, 180, 150), 2)
        for k, (x, y, _) in enumerate(ann.keypoints):
            cv2.circle(img, (int(x), int(y)), 2, (40 + 10 * k, 250, 90), -1)
        out.append((img, Sample(i + 1, f"{i}.png", size, size, model, [ann])))
    return out


def tiny_config(**train):
    c = cfg.default_config()
    c["model"] = "hand"
    c["network"]["backbone"] = "compact-tiny"
    c["augment"].update(crop_size=65, base_scale=1.0)
    c["train"].update(epochs=2, batch_size=2, workers=0, val_images=2, log_every=1, threads=1)
    c["optim"].update(warmup_steps=2)
    c["train"].update(train)
    return c


def test_schedule_shapes():
    o = cfg.OptimSettings(warmup_steps=10, schedule="cosine", min_lr_ratio=0.0)
    assert lr_factor(0, 0.0, o) == pytest.approx(0.1)
    assert lr_factor(10, 0.0, o) == pytest.approx(1.0)
    assert lr_factor(100, 1.0, o) == pytest.approx(0.0)
    s = cfg.OptimSettings(warmup_steps=0, schedule="step", step_milestones=(0.5,), step_gamma=0.1)
    assert lr_factor(5, 0.6, s) == pytest.approx(0.1)


def test_flip_swaps_left_and_right():
    model = "hand-body-nzl"
    km = get_model(model)
    ann = posed_instance(model, (60, 50), 60)
    img = np.zeros((121, 121, 3), np.uint8)
    s = Sample(1, "x", 121, 121, model, [ann])
    c = AugmentConfig(crop_size=121, scale_range=(1, 1), rotate_degrees=0, flip_probability=1.0, jitter=0, crop_bias=0)
    _, out = augment(img, s, c, np.random.default_rng(0))
    k = out.annotations[0].keypoints
    li, ri = km.index("left_wrist"), km.index("right_wrist")
    # the new left wrist is the mirror image of the old right wrist
    assert k[li, 1] == pytest.approx(ann.keypoints[ri, 1], abs=1e-6)
    assert abs((k[li, 0] - 60) + (ann.keypoints[ri, 0] - 60)) < 1.01


def _forearm_leaving_the_frame(size: int = 193) -> Sample:
    """A hand-body-nzl person whose left hand is in the frame and whose left elbow is below it:
    joints past the border are unlabelled and marked `outside`, as the synthetic world has them."""
    model = "hand-body-nzl"
    km = get_model(model)
    pose = np.asarray(km.pose, dtype=np.float64)
    xy = (pose - pose[km.index("left_wrist")]) * 60.0 + np.array([size * 0.5, size - 40.0])
    off = ~((xy >= 0) & (xy <= size - 1)).all(axis=1)
    assert off[km.index("left_elbow")] and not off[km.index("left_wrist")]
    kps = np.c_[xy, np.where(off, 0.0, 2.0)]
    return Sample(1, "x", size, size, model, [Annotation(model, kps, outside=off, extra={"tag": 7})],
                  source="test", extra={"scene": 3})


def test_training_augmentation_keeps_off_frame_joints_and_their_bone_targets():
    """The path training takes (PoseDataset -> augment -> encoder) keeps `Annotation.outside`: the
    bones to an out-of-frame joint have as many CAF positives as when the sample is encoded as it is."""
    from pifhands.fields.encoder import encode_sample

    sample = _forearm_leaving_the_frame()
    km = get_model(sample.model)
    identity = AugmentConfig(crop_size=sample.width, scale_range=(1, 1), rotate_degrees=0, flip_probability=0,
                             crop_bias=0, jitter=0)
    fields = cfg.field_config(cfg.default_config())
    img = np.zeros((sample.height, sample.width, 3), np.uint8)
    _, out = augment(img, sample, identity, np.random.default_rng(0))
    ann = out.annotations[0]
    np.testing.assert_array_equal(ann.outside, sample.annotations[0].outside)
    np.testing.assert_allclose(ann.keypoints, sample.annotations[0].keypoints, atol=1e-9)
    assert ann.extra == {"tag": 7} and out.source == "test" and out.extra == {"scene": 3}
    off = sample.annotations[0].outside
    bones = np.asarray(km.bones)
    to_off = off[bones[:, 0]] | off[bones[:, 1]]  # bones with an end out of frame
    forearm = km.bones.index((km.index("left_wrist"), km.index("left_elbow")))
    expected = encode_sample(sample, sample.width, sample.height, fields).to_dict()["caf_conf"]
    _, targets, _ = PoseDataset([(img, sample)], identity, fields)[(0, 0)]
    got = targets["caf_conf"].numpy()
    assert (expected[forearm] == 1).sum() >= 5  # the forearm that leaves the frame is a target
    assert (got[to_off] == 1).sum() == (expected[to_off] == 1).sum()
    np.testing.assert_array_equal(got[to_off], expected[to_off])


def test_a_flip_permutes_the_off_frame_flags_with_the_keypoints():
    sample = _forearm_leaving_the_frame()
    km = get_model(sample.model)
    flip = AugmentConfig(crop_size=sample.width, scale_range=(1, 1), rotate_degrees=0, flip_probability=1.0,
                         crop_bias=0, jitter=0)
    img = np.zeros((sample.height, sample.width, 3), np.uint8)
    _, out = augment(img, sample, flip, np.random.default_rng(0))
    np.testing.assert_array_equal(out.annotations[0].outside, sample.annotations[0].outside[list(km.flip)])
    assert out.annotations[0].outside[km.index("right_elbow")]


def test_augment_keeps_keypoints_on_the_image_content():
    recs = toy_records(1, size=97)
    img, s = recs[0]
    c = AugmentConfig(crop_size=81, scale_range=(0.8, 1.2), rotate_degrees=30, jitter=0)
    for seed in range(4):
        out, o = augment(img, s, c, np.random.default_rng(seed))
        assert out.shape == (81, 81, 3) and o.width == 81
        for x, y, v in o.annotations[0].keypoints:
            if 3 <= x < 78 and 3 <= y < 78:  # keypoints were drawn as bright dots
                assert out[int(round(y)) - 1:int(round(y)) + 2, int(round(x)) - 1:int(round(x)) + 2, 1].max() > 80


def test_sampler_is_deterministic_and_resumable():
    a = list(EpochSampler(10, 3, 1))
    b = list(EpochSampler(10, 3, 1, start=4))
    assert a[4:] == b and a != list(EpochSampler(10, 3, 2))
    ds = PoseDataset(toy_records(3), AugmentConfig(crop_size=65))
    x1, t1, _ = ds[a[0]] if a[0][0] < 3 else ds[(0, 5)]
    x2, t2, _ = ds[a[0]] if a[0][0] < 3 else ds[(0, 5)]
    assert torch.equal(x1, x2)


def test_training_runs_logs_and_resumes_exactly(tmp_path):
    recs = toy_records(8)
    val = toy_records(2, seed=9)
    conf = tiny_config(checkpoint_every=1)
    full = Trainer(conf, tmp_path / "full", recs, val, progress=False)
    full.run()
    # interrupted run: "killed" during step 6 of 8 (after the checkpoint of step 5)
    part = Trainer(conf, tmp_path / "part", recs, val, progress=False)
    real_step = part.train_step

    def dying_step(*a, **k):
        if part.step == 5:
            raise KeyboardInterrupt
        return real_step(*a, **k)

    part.train_step = dying_step
    with pytest.raises(KeyboardInterrupt):
        part.run()
    resumed = Trainer(conf, tmp_path / "part", recs, val, resume=True, progress=False)
    assert resumed.step == 5
    resumed.run()
    for k, v in full.net.state_dict().items():
        assert torch.equal(v, resumed.net.state_dict()[k]), k
    log = [json.loads(line) for line in (tmp_path / "full" / "log.jsonl").read_text().splitlines()]
    assert log[0]["type"] == "config" and log[0]["config"]["model"] == "hand"
    assert any(r["type"] == "train" and "cif.conf" in r["loss"] for r in log)
    assert any(r["type"] == "val" and "AP" in r for r in log)
    assert (tmp_path / "full" / "loss.png").is_file() and (tmp_path / "full" / "ap.png").is_file()
    ck = torch.load(tmp_path / "full" / "last.pt", weights_only=True)
    assert ck["train_state"]["epoch"] == 2 and "optimizer" in ck["train_state"]


def test_nan_loss_stops_and_keeps_last_checkpoint(tmp_path):
    recs = toy_records(4)
    conf = tiny_config(epochs=3)
    t = Trainer(conf, tmp_path, recs, progress=False)
    real_step = t.train_step

    def poisoned(images, targets):
        if t.epoch == 1:
            with torch.no_grad():  # a blown-up weight: the loss becomes NaN
                t.net.cif.conv.bias.fill_(float("nan"))
        return real_step(images, targets)

    t.train_step = poisoned
    with pytest.raises(TrainingDiverged, match="untouched"):
        t.run()
    ck = torch.load(tmp_path / "last.pt", weights_only=True)
    assert ck["train_state"]["epoch"] == 1
    assert all(torch.isfinite(v).all() for v in ck["state_dict"].values() if v.dtype.is_floating_point)


def test_missing_dataset_names_path_and_alternative(tmp_path):
    from pifhands.errors import UserError
    from pifhands.training.records import dataset_records
    c = cfg.default_config()
    c["dataset"] = "mpii-nzl"
    c["data"]["root"] = str(tmp_path)
    with pytest.raises(UserError, match="dataset 'synthetic'") as e:
        dataset_records(c, "train")
    assert str(tmp_path / "mpii-nzl") in str(e.value)


def test_recipes_load_and_override():
    for name in ("hand", "hand-body-nzl", "body-mpii"):
        c = cfg.load_recipe(name)
        assert c["model"] == name
        assert "default" in c["decoder"]
    c = cfg.apply_overrides(cfg.load_recipe("hand"), ["optim.lr=0.5", "loss.focal_gamma=2"])
    assert c["optim"]["lr"] == 0.5 and c["loss"]["focal_gamma"] == 2
    from pifhands.errors import UserError
    with pytest.raises(UserError):
        cfg.apply_overrides(c, ["optim.lrr=1"])
    # the targets' grid follows the head's stride, or training stops with both settings named
    assert cfg.field_config(cfg.apply_overrides(cfg.load_recipe("hand"), ["network.head.stride=4",
                                                                            "fields.stride=4"])).stride == 4
    with pytest.raises(UserError, match="fields.stride.*network.head.stride"):
        cfg.field_config(cfg.apply_overrides(cfg.load_recipe("hand"), ["network.head.stride=4"]))


def test_sgd_with_ema_and_step_schedule(tmp_path):
    recs = toy_records(4)
    conf = tiny_config(epochs=1)
    conf["optim"].update(optimizer="sgd", lr=0.01, ema_decay=0.9, schedule="step")
    t = Trainer(conf, tmp_path, recs, toy_records(1, seed=3), progress=False)
    assert isinstance(t.optimizer, torch.optim.SGD) and t.optimizer.defaults["nesterov"]
    t.run()
    ck = torch.load(tmp_path / "last.pt", weights_only=True)
    assert ck["ema_state_dict"] is not None
    from pifhands.network.checkpoint import load_network
    net = load_network(tmp_path / "last.pt")  # EMA weights by default
    k = "cif.conv.weight"
    assert torch.equal(net.state_dict()[k], ck["ema_state_dict"][k])


def test_resume_after_the_process_is_killed(tmp_path):
    """SIGKILL a real `pifhands train` run mid-way; --resume then ends with the weights of an
    uninterrupted run (checkpoints are written atomically, so the kill never leaves a torn one)."""
    import signal
    import subprocess
    import sys
    import time

    args = [sys.executable, "-m", "pifhands.cli.main", "train", "--model", "hand", "--dataset", "synthetic",
            "--backbone", "compact-tiny", "--train-images", "8", "--val-images", "2", "--crop-size", "65",
            "--batch-size", "2", "--epochs", "4", "--workers", "0", "--threads", "1", "--checkpoint-every", "1",
            "--warmup-steps", "2", "--no-progress", "--no-hand-zoom",  # the scene network's resume is what is checked
            "--set", f"data.cache_dir={tmp_path / 'cache'}"]
    full = tmp_path / "full"
    subprocess.run(args + ["--out", str(full)], check=True, capture_output=True, timeout=300)
    part = tmp_path / "part"
    proc = subprocess.Popen(args + ["--out", str(part)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    killed_at = None
    while time.time() < deadline and proc.poll() is None:
        log = part / "log.jsonl"
        steps = [json.loads(line).get("step", 0) for line in log.read_text().splitlines() if line.strip()] \
            if log.is_file() else []
        if max(steps, default=0) >= 5:
            proc.send_signal(signal.SIGKILL)
            killed_at = max(steps)
            break
        time.sleep(0.05)
    proc.wait(timeout=60)
    assert killed_at is not None, "the run ended before it could be killed"
    state = torch.load(part / "last.pt", weights_only=True)["train_state"]
    assert 0 < state["step"] < 16  # stopped mid-way (16 steps in all)
    subprocess.run(args + ["--out", str(part), "--resume"], check=True, capture_output=True, timeout=300)
    a = torch.load(full / "last.pt", weights_only=True)
    b = torch.load(part / "last.pt", weights_only=True)
    assert b["train_state"]["step"] == a["train_state"]["step"] == 16
    for k, v in a["state_dict"].items():
        assert torch.equal(v, b["state_dict"][k]), k


def test_a_training_set_smaller_than_one_batch_stops_with_a_message(tmp_path):
    from pifhands.synthetic import scene as synthetic
    from pifhands.errors import UserError
    from pifhands.training.trainer import Trainer

    c = cfg.load_recipe("hand")
    c["network"]["backbone"] = "compact-tiny"
    c["train"].update(batch_size=4, val_images=0)
    records = list(synthetic.iter_samples("bench", "val", 2, "hand"))
    with pytest.raises(UserError, match="fewer than one batch"):
        Trainer(c, tmp_path / "run", records, progress=False)


def _global_state():
    return torch.get_rng_state(), np.random.get_state()[1].copy(), torch.get_num_threads()


def test_constructing_a_trainer_changes_no_process_state_and_its_weights_follow_the_seed(tmp_path):
    """The network's initial weights come from train.seed alone; torch's and NumPy's global generators
    and torch's thread count are as they were (the caller sets them, with prepare_process)."""
    recs = toy_records(4)
    conf = tiny_config(threads=1)
    torch.manual_seed(123)
    np.random.seed(123)
    before = _global_state()
    a = Trainer(conf, tmp_path / "a", recs, progress=False)
    after = _global_state()
    assert torch.equal(before[0], after[0]) and np.array_equal(before[1], after[1]) and before[2] == after[2]
    torch.rand(5)  # the global generator elsewhere: no effect on the next run's weights
    b = Trainer(conf, tmp_path / "b", recs, progress=False)
    c = Trainer(tiny_config(seed=1), tmp_path / "c", recs, progress=False)
    for k, v in a.net.state_dict().items():
        assert torch.equal(v, b.net.state_dict()[k]), k
    assert not all(torch.equal(v, c.net.state_dict()[k]) for k, v in a.net.state_dict().items())


def test_prepare_process_sets_threads_and_global_seeds():
    from pifhands.training.trainer import prepare_process

    threads = torch.get_num_threads()
    try:
        prepare_process(tiny_config(seed=5, threads=1))
        assert torch.get_num_threads() == 1
        x, y = torch.rand(3), np.random.rand(3)
        prepare_process(tiny_config(seed=5, threads=None))
        assert torch.equal(x, torch.rand(3)) and np.array_equal(y, np.random.rand(3))
    finally:
        torch.set_num_threads(threads)


def test_logged_loss_is_the_mean_over_the_steps_of_its_window(tmp_path):
    """3 steps per epoch, a record every 2 steps: the records at an epoch's end and at the first full
    window of the next epoch average the steps they hold (1 and 2 steps), not log_every steps."""
    recs = toy_records(6)
    conf = tiny_config(epochs=2, log_every=2, val_images=0)
    t = Trainer(conf, tmp_path, recs, progress=False)
    real_step = t.train_step
    totals = []

    def recorded(*a, **k):
        parts = real_step(*a, **k)
        totals.append(parts["total"])
        return parts

    t.train_step = recorded
    t.run()
    log = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    train = [(r["step"], r["loss"]["total"]) for r in log if r["type"] == "train"]
    assert [s for s, _ in train] == [2, 3, 4, 6]
    expected = [np.mean(totals[0:2]), totals[2], totals[3], np.mean(totals[4:6])]
    np.testing.assert_allclose([v for _, v in train], expected, rtol=1e-12)


def test_loss_window_means_and_restarts():
    from pifhands.training.log import LossWindow

    w = LossWindow()
    assert not w
    w.add({"total": 1.0, "lr": 0.1})
    w.add({"total": 3.0, "lr": 0.3})
    assert w and w.take_mean() == pytest.approx({"total": 2.0, "lr": 0.2})
    assert not w
    w.add({"total": 5.0})
    assert w.take_mean() == {"total": 5.0}


def _import_order_probe(argv: list[str]) -> dict:
    """Run `pifhands ARGV` in a fresh interpreter (no OMP_WAIT_POLICY set); report the variable when torch
    was first imported (None: not set then; 'never': torch not imported) and at the end."""
    import os
    import subprocess
    import sys

    code = f"""
import json, os, sys
seen = {{}}
class Probe:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" and "at_torch" not in seen:
            seen["at_torch"] = os.environ.get("OMP_WAIT_POLICY")
        return None
sys.meta_path.insert(0, Probe())
from pifhands.cli.main import main
try:
    main({argv!r})
except SystemExit:
    pass
print(json.dumps({{"at_torch": seen.get("at_torch", "never"), "at_end": os.environ.get("OMP_WAIT_POLICY")}}))
"""
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True,
                         timeout=300)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_only_the_train_command_asks_openmp_to_wait_passively_before_torch_loads(tmp_path):
    train = _import_order_probe(["train", "--help"])
    assert train["at_end"] == "PASSIVE" and train["at_torch"] in ("PASSIVE", "never")
    other = _import_order_probe(["plot-log", str(tmp_path / "missing.jsonl")])
    assert other["at_end"] is None
