"""Image reading, the Predictor API and the predict command."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from pifhands._util.image_io import ImageReadError, read_image
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.evaluation.networks import evaluate_checkpoint
from pifhands.inference.outputs import image_id_of, prediction_record
from pifhands.inference.predictor import Predictor
from tests.helpers import posed_instance


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    p = tmp_path_factory.mktemp("ck") / "model.pt"
    save_checkpoint(p, net, {"model": "hand", "augment": {"base_scale": 1.0},
                             "decoder": {"default": {"seed_threshold": 0.005, "instance_threshold": 0.0,
                                                     "keypoint_threshold": 0.0, "cif_threshold": 0.005}}})
    return p


def hostile_files(d: Path) -> dict[str, bool]:
    """name -> readable?"""
    d.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(d / "ok.jpg", quality=90)
    data = (d / "ok.jpg").read_bytes()
    (d / "truncated.jpg").write_bytes(data[: len(data) // 2])
    (d / "text.jpg").write_text("this is not an image\n")
    (d / "empty.png").write_bytes(b"")
    Image.fromarray(rgb[:3, :5]).save(d / "tiny.png")
    Image.fromarray((rng.integers(0, 65535, (30, 20))).astype(np.uint16)).save(d / "deep16.png")
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 128, np.uint8)]), "RGBA").save(d / "alpha.png")
    Image.fromarray(rgb[:, :, 0], "L").save(d / "gray.png")
    img = Image.fromarray(rgb)
    exif = img.getexif()
    exif[0x0112] = 6  # rotate 90 degrees on display
    img.save(d / "rotated.jpg", exif=exif)
    return {"ok.jpg": True, "truncated.jpg": False, "text.jpg": False, "empty.png": False, "tiny.png": True,
            "deep16.png": True, "alpha.png": True, "gray.png": True, "rotated.jpg": True}


def test_read_image_modes(tmp_path):
    expected = hostile_files(tmp_path)
    for name, readable in expected.items():
        if readable:
            im = read_image(tmp_path / name)
            assert im.dtype == np.uint8 and im.ndim == 3 and im.shape[2] == 3, name
        else:
            with pytest.raises(ImageReadError):
                read_image(tmp_path / name)
    assert read_image(tmp_path / "rotated.jpg").shape[:2] == (50, 40)  # EXIF orientation applied
    assert read_image(tmp_path / "deep16.png").max() > 200  # 16 bit scaled, not clipped to 255 values of 65535
    with pytest.raises(ImageReadError, match="no such file"):
        read_image(tmp_path / "missing.png")


def test_predictor_maps_back_to_original_pixels(checkpoint):
    p = Predictor(checkpoint, scale=0.5, batch_size=2)
    imgs = [np.zeros((70, 90, 3), np.uint8), np.zeros((3, 5, 3), np.uint8)]
    preds = p.predict_arrays(imgs)
    assert len(preds) == 2 and preds[1].width == 5 and preds[1].height == 3
    for pred in preds:
        for a in pred.annotations:
            assert a.keypoints.shape == (21, 3)
    rec = prediction_record(preds[0], "hand", p.model.keypoints)
    json.dumps(rec)
    assert rec["model"] == "hand" and len(rec["keypoint_names"]) == 21
    assert image_id_of("a/000012.jpg") == 12 and image_id_of("x.jpg") is None


def test_evaluate_checkpoint_returns_ap_and_timing(checkpoint):
    from pifhands.annotations.sample import Sample
    ann = posed_instance("hand", (40, 40), 40)
    pairs = [(np.zeros((81, 81, 3), np.uint8), Sample(1, "a", 81, 81, "hand", [ann]))]
    stats = evaluate_checkpoint(checkpoint, pairs)
    for k in ("AP", "AR", "AP50", "network_seconds_per_image", "decoder_seconds_per_image", "AP_by_hand_size"):
        assert k in stats


def test_predict_command_skips_hostile_files(tmp_path, checkpoint):
    from pifhands.cli import predict as cmd
    import argparse
    expected = hostile_files(tmp_path / "in")
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    cmd.register(sub)
    out = tmp_path / "out"
    args = parser.parse_args(["predict", str(tmp_path / "in"), "--checkpoint", str(checkpoint),
                              "-o", str(out), "--batch-size", "3", "--image-output"])
    rc = args.func(args)
    assert rc == 1  # something was skipped
    written = {p.name for p in out.glob("*.json")}
    for name, readable in expected.items():
        assert ((Path(name).stem + ".json") in written) == readable, name
    for p in out.glob("*.json"):
        rec = json.loads(p.read_text())
        assert rec["model"] == "hand" and isinstance(rec["annotations"], list)
    assert not list(out.glob(".*tmp"))


class _OracleNet(torch.nn.Module):
    """Returns raw head tensors that decode exactly to the targets of the image it is shown."""

    def __init__(self, model: str, annotations_by_size):
        super().__init__()
        from pifhands.network.model import NetworkConfig, PoseNetwork
        self.inner = PoseNetwork(model, NetworkConfig(backbone="compact-tiny"))
        self.keypoint_model = self.inner.keypoint_model
        self.config = self.inner.config
        self.stride = 8
        self.lookup = annotations_by_size

    def fields(self, images):
        from pifhands.fields.encoder import encode_annotations
        h, w = images.shape[-2:]
        raws = {"cif": [], "caf": []}
        for anns in self.lookup:
            t = encode_annotations(anns, self.keypoint_model, w, h).to_dict()
            for name, keys, scales in (("cif", ["cif_xy"], ["cif_scale"]),
                                       ("caf", ["caf_xy1", "caf_xy2"], ["caf_scale1", "caf_scale2"])):
                conf = np.nan_to_num(t[f"{name}_conf"], nan=0.0)
                f, gh, gw = conf.shape
                n = len(keys)
                raw = np.zeros((f, 1 + 4 * n, gh, gw), np.float32)
                raw[:, 0] = np.where(conf > 0, 9.0, -9.0)
                for p, k in enumerate(keys):
                    raw[:, 1 + 2 * p] = np.nan_to_num(t[k][:, 0] / 8 - np.arange(gw)[None, :])
                    raw[:, 2 + 2 * p] = np.nan_to_num(t[k][:, 1] / 8 - np.arange(gh)[:, None])
                raw[:, 1 + 2 * n:1 + 3 * n] = -6.0
                for p, k in enumerate(scales):
                    v = np.maximum(np.nan_to_num(t[k], nan=8.0) / 8, 1e-3)
                    raw[:, 1 + 3 * n + p] = np.log(np.expm1(v))
                raws[name].append(torch.from_numpy(raw))
        return self.inner.decode({k: torch.stack(v) for k, v in raws.items()})

    def eval(self):
        return self


def test_prediction_path_round_trips_perfect_fields():
    """Perfect fields through resize, decode and the mapping back give AP 1 at any scale."""
    from pifhands.annotations.sample import Sample
    from pifhands.evaluation.networks import evaluate_predictor
    ann = posed_instance("hand", (60.3, 50.7), 70)
    sample = Sample(1, "a", 121, 101, "hand", [ann])
    for scale in (1.0, 0.5):
        scaled = ann.copy()
        scaled.keypoints[:, :2] = (ann.keypoints[:, :2] + 0.5) * scale - 0.5
        scaled.area = ann.instance_area() * scale ** 2
        net = _OracleNet("hand", [[scaled]])
        pred = Predictor(net, scale=scale)
        stats = evaluate_predictor(pred, [(np.zeros((101, 121, 3), np.uint8), sample)])
        assert stats["AP"] > 0.99, (scale, stats["AP"])


def _same_annotations(a_list, b_list) -> None:
    assert len(a_list) == len(b_list)
    for a, b in zip(a_list, b_list):
        assert np.array_equal(a.keypoints, b.keypoints) and a.score == b.score


def test_public_steps_compose_to_predict_arrays(checkpoint):
    """preprocess -> forward -> decode -> to_original is exactly what predict_arrays returns,
    and the grid's field cache sees the very fields forward gives."""
    from pifhands.evaluation.fieldcache import FieldCache, decode_entry, fill_from_predictor, network_fields
    from pifhands.annotations.sample import Sample

    rng = np.random.default_rng(3)
    images = [rng.integers(0, 255, (70, 90, 3), dtype=np.uint8), rng.integers(0, 255, (50, 41, 3), dtype=np.uint8)]
    p = Predictor(checkpoint, scale=0.75, batch_size=2)
    batch = p.preprocess(images)
    assert batch.pixels.shape[1:3] == (57, 73) and (batch.pixels.shape[1] - 1) % p.net.stride == 0
    assert batch.originals == ((70, 90), (50, 41)) and batch.sizes == ((52, 68), (38, 31))
    fields, _ = p.forward(batch)
    steps = [p.to_original(p.decode(f), f.fx, f.fy) for f in fields]
    preds = p.predict_arrays(images)
    assert sum(len(a) for a in steps) > 0
    for anns, pred, f in zip(steps, preds, fields):
        _same_annotations(anns, pred.annotations)
        assert (pred.width, pred.height) == (f.width, f.height)
    # one image at a time (the field cache's way): the same fields on the image's own cells
    single = Predictor(checkpoint, scale=0.75)
    for image, pred in zip(images, preds):
        f, _ = network_fields(single, image)
        _same_annotations(single.to_original(single.decode(f), f.fx, f.fy),
                          single.predict_arrays([image])[0].annotations)
    samples = [Sample(i + 1, f"{i}.png", im.shape[1], im.shape[0], "hand", []) for i, im in enumerate(images)]
    with FieldCache("hand", single.net.stride, dtype=np.float32) as cache:
        fill_from_predictor(cache, single, zip(images, samples))
        for s, image in zip(samples, images):
            expected = single.predict_arrays([image])[0].annotations
            got = decode_entry(cache, s.image_id, single_decoder(single))
            assert len(got) == len(expected)
            for a, b in zip(got, expected):
                assert np.allclose(a.keypoints, b.keypoints, atol=1e-3) and abs(a.score - b.score) < 1e-4


def single_decoder(predictor):
    from pifhands.decoder import CompositeFieldDecoder

    return CompositeFieldDecoder(predictor.model, predictor.net.stride, predictor.decoder_config)


def test_decoder_threshold_precedence(checkpoint, tmp_path):
    """Command line > recipe decoder.<dataset> > recipe decoder.default > DecoderConfig's default,
    the same through every entry point."""
    import argparse

    from pifhands.cli.common import add_decoder_arguments, decoder_config_from_args
    from pifhands.decoder import DecoderConfig
    from pifhands.inference.thresholds import resolve_decoder_config
    from pifhands.training.recipe import Recipe, decoder_config, load_recipe

    recipe = {"decoder": {"default": {"seed_threshold": 0.3, "instance_threshold": 0.2},
                          "mpii": {"seed_threshold": 0.1}}}
    builtin = DecoderConfig()
    c = resolve_decoder_config(recipe, "mpii", {"seed_threshold": 0.05, "instance_threshold": None})
    assert c.seed_threshold == 0.05                      # command line
    c = resolve_decoder_config(recipe, "mpii")
    assert c.seed_threshold == 0.1                       # recipe, per dataset
    assert c.instance_threshold == 0.2                   # recipe default
    assert c.keypoint_threshold == builtin.keypoint_threshold  # built-in
    assert resolve_decoder_config(recipe, "coco").seed_threshold == 0.3
    assert resolve_decoder_config(None, "mpii") == builtin
    with pytest.raises(ValueError, match="seed_thresh"):
        resolve_decoder_config({"decoder": {"default": {"seed_thresh": 0.1}}})
    # the command line's parser, the recipe module and the Predictor resolve alike
    parser = argparse.ArgumentParser()
    add_decoder_arguments(parser)
    args = parser.parse_args(["--instance-threshold", "0.07", "--no-keypoint-nms"])
    from_args = decoder_config_from_args(args, recipe, "mpii")
    assert (from_args.seed_threshold, from_args.instance_threshold, from_args.nms) == (0.1, 0.07, False)
    assert decoder_config(recipe, "mpii", {"instance_threshold": 0.07, "nms": False}) == from_args
    assert Recipe.from_config(recipe).decoder.config("mpii", {"instance_threshold": 0.07, "nms": False}) == from_args
    stored = Predictor(checkpoint).decoder_config   # its recipe names no training dataset: decoder.default
    assert (stored.seed_threshold, stored.cif_threshold) == (0.005, 0.005)
    assert stored.caf_threshold == builtin.caf_threshold
    assert Predictor(checkpoint, seed_threshold=0.5).decoder_config.seed_threshold == 0.5
    for name in ("hand", "body-mpii", "hand-body-nzl"):
        config = load_recipe(name)
        view = Recipe.from_config(config)
        assert view.decoder.config("synthetic") == decoder_config(config, "synthetic")
        assert view.optim.to_dict() == config["optim"] and view.train.to_dict() == config["train"]
        assert view.network.to_dict() == config["network"] and view.fields.stride == config["fields"]["stride"]
