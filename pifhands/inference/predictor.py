"""Prediction from code: `Predictor` turns images (arrays or files) into `Annotation` lists.

Example::

    >>> from pifhands.inference import Predictor
    >>> predictor = Predictor("outputs/run/last.pt", long_edge=321)       # doctest: +SKIP
    >>> annotations = predictor.predict_image(rgb_uint8_array)          # doctest: +SKIP

The steps are public, and `predict_arrays` composes them:

1. `preprocess(images)`: resize (by `long_edge`, else by `scale`, else by the training recipe's
   resolution) and pad at the bottom/right to k * stride + 1 pixels: an `InputBatch` that keeps
   what maps each image back;
2. `forward(batch)`: the network (in the predictor's backend, `pifhands.inference.backends`:
   PyTorch or ONNX Runtime), giving each image's decoded CIF/CAF fields cropped to its own
   cells (`ImageFields`);
3. `decode(fields)`: the greedy decoder (skipped where no CIF cell reaches `cif_threshold`);
4. `to_original(annotations, fx, fy)`: keypoints back onto the original pixel grid (pixel centres
   at integers);
5. `zoom(image, annotations)`: where the checkpoint carries a hand zoom network (and
   `hand_zoom` is not False), each found hand is cut out of the original image, enlarged and
   re-estimated (`pifhands.handzoom.stage`).

The same steps serve `pifhands predict`, in-process evaluation, the grid's field cache and the
benchmarks, so saved predictions and in-process figures agree.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

import cv2
import numpy as np
import torch

from pifhands._util.image_io import PAD_VALUE, ImageReadError, read_image
from pifhands.annotations.sample import Annotation
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig
from pifhands.inference.backends import make_backend
from pifhands.inference.thresholds import StoredRecipe, as_decoder_config, checkpoint_recipe

#: smallest padded input side
MIN_SIDE = 33


@dataclass
class Prediction:
    """Result for one image: its annotations, or the reason it was skipped."""

    source: str
    annotations: list[Annotation] = field(default_factory=list)
    width: int = 0
    height: int = 0
    error: str | None = None
    network_seconds: float = 0.0
    decoder_seconds: float = 0.0
    zoom_seconds: float = 0.0


@dataclass(frozen=True)
class InputBatch:
    """Network input of a batch: padded pixels and, per image, what maps it back.

    `factors[i]` = (fx, fy), network-input over original pixels; `sizes[i]` / `originals[i]` the
    (height, width) of image i after resizing / as given.
    """

    pixels: np.ndarray                       # (N, H, W, 3) uint8, padded with PAD_VALUE
    sizes: tuple[tuple[int, int], ...]
    originals: tuple[tuple[int, int], ...]
    factors: tuple[tuple[float, float], ...]

    def __len__(self) -> int:
        return len(self.sizes)


@dataclass(frozen=True)
class ImageFields:
    """One image's decoded fields on its own cells, and the factors back to its original pixels."""

    cif: np.ndarray      # (K, 5, h, w)
    caf: np.ndarray      # (B, 9, h, w)
    fx: float
    fy: float
    width: int           # original image size
    height: int


def padded_side(side: int, stride: int) -> int:
    """The smallest k * stride + 1 >= max(side, MIN_SIDE)."""
    return -(-(max(MIN_SIDE, side) - 1) // stride) * stride + 1


def votes_anywhere(cif: np.ndarray, config: DecoderConfig) -> bool:
    """Whether any CIF cell reaches the decoder's `cif_threshold` (else decoding finds nothing)."""
    return float(cif[:, 0].max(initial=0.0)) >= max(config.cif_threshold, 1e-6)


def to_original(annotations: list[Annotation], fx: float, fy: float) -> list[Annotation]:
    """Map keypoints (and the decoder's per-joint `scales`) from network-input pixels to the
    original image (in place; boxes dropped)."""
    for a in annotations:
        kp = a.keypoints
        kp[:, 0] = (kp[:, 0] + 0.5) / fx - 0.5
        kp[:, 1] = (kp[:, 1] + 0.5) / fy - 0.5
        if "scales" in a.extra:
            a.extra["scales"] = [round(float(s) / float(np.sqrt(fx * fy)), 3) for s in a.extra["scales"]]
        a.bbox = None
        a.area = None
    return annotations


class Predictor:
    """Load a checkpoint (or take a network) and predict annotations for images.

    Args:
        checkpoint: path of a pifhands checkpoint, or a `PoseNetwork` (any module with `fields`,
            `keypoint_model` and `stride`).
        decoder: a `DecoderConfig` or a dict of its fields; None: the checkpoint's stored recipe
            (`pifhands.inference.thresholds.stored_decoder_config`, for `dataset`).
        long_edge: resize so that the longer side has this many pixels (wins over `scale`).
        scale: resize factor; None: the recipe's training resolution (`augment.base_scale`).
        batch_size: images per forward pass.
        device: torch device string.
        use_ema: use the EMA weights when the checkpoint has them.
        dataset: with `decoder` None, the recipe's `decoder.<dataset>` over its `decoder.default`;
            None: the dataset the checkpoint was trained on (its recipe's `dataset`).
        hand_zoom: True: the checkpoint's hand zoom network when it has one; False: none; a
            `pifhands.handzoom.stage.HandZoom` to use; or a mapping of `ZoomConfig` settings that
            replace the checkpoint's (e.g. {"passes": 2}).
        backend: what runs the network in `forward`: 'torch', 'onnxruntime' or a backend object
            (`pifhands.inference.backends`); the hand zoom stage runs in PyTorch either way.
        onnx_model: with backend 'onnxruntime', the exported model (a file or bytes) to run;
            None: the network exported in memory.
        recipe: the training recipe (a `StoredRecipe`, a typed training recipe or its dict) whose
            decoder thresholds and training scale apply when `decoder` / `scale` are None; None:
            the checkpoint's stored recipe (none for a network given as a module: the built-in
            decoder settings).
        **thresholds: decoder overrides, e.g. seed_threshold=0.05 (None: not given).
    """

    def __init__(self, checkpoint: Any, decoder: DecoderConfig | Mapping[str, Any] | None = None,
                 long_edge: int | None = None, scale: float | None = None, batch_size: int = 1,
                 device: str = "cpu", use_ema: bool = True, dataset: str | None = None,
                 hand_zoom: Any = True, backend: Any = "torch", onnx_model: Any = None,
                 recipe: Any = None, **thresholds: Any) -> None:
        from pifhands.handzoom.stage import HandZoom
        from pifhands.network.checkpoint import load_network, read_checkpoint

        stored: Any = None
        data: Mapping[str, Any] = {}
        if isinstance(checkpoint, torch.nn.Module):  # a PoseNetwork (or anything with .fields)
            self.net = checkpoint
        else:  # a path, or a checkpoint's contents already read (read_checkpoint)
            data = checkpoint if isinstance(checkpoint, Mapping) else read_checkpoint(checkpoint)
            stored = checkpoint_recipe(data)
            self.net = load_network(data, use_ema=use_ema, source=None if isinstance(checkpoint, Mapping)
                                    else str(checkpoint))
        #: what decoding reads of the training recipe (typed), and the whole recipe it came from
        self.stored = StoredRecipe.from_config(recipe if recipe is not None else stored)
        self.recipe: dict[str, Any] = dict(self.stored.config)
        if isinstance(hand_zoom, HandZoom):
            self.hand_zoom: HandZoom | None = hand_zoom
        elif isinstance(hand_zoom, Mapping):  # the checkpoint's zoom network with settings replaced
            self.hand_zoom = HandZoom.from_checkpoint(data, device, **hand_zoom)
        else:
            self.hand_zoom = HandZoom.from_checkpoint(data, device) if hand_zoom else None
        self.device = torch.device(device)
        self.net.to(self.device).eval()
        self.model = self.net.keypoint_model
        self.backend = make_backend(backend, self.net, self.device, onnx_model, self.recipe)
        if decoder is None:
            self.decoder_config = self.stored.decoder_config(dataset, thresholds)
        else:
            self.decoder_config = as_decoder_config(decoder).updated(**thresholds)
        self.long_edge = long_edge
        self.scale = scale if scale is not None else self.stored.base_scale
        self.batch_size = max(1, int(batch_size))

    # ---- the steps -----------------------------------------------------------------------------
    def resize(self, image: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The image at the network's input size, and the factors (fx, fy) from original pixels."""
        h, w = image.shape[:2]
        f = self.long_edge / max(h, w) if self.long_edge else self.scale
        rw, rh = max(1, round(w * f)), max(1, round(h * f))
        if (rw, rh) != (w, h):
            interp = cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR
            image = cv2.resize(image, (rw, rh), interpolation=interp)
        return image, rw / w, rh / h

    def preprocess(self, images: Sequence[np.ndarray]) -> InputBatch:
        """Resize each RGB uint8 image and pad them into one batch (bottom/right, k * stride + 1)."""
        stride = self.net.stride
        resized = [self.resize(np.asarray(im)) for im in images]
        hp = padded_side(max(r[0].shape[0] for r in resized), stride)
        wp = padded_side(max(r[0].shape[1] for r in resized), stride)
        pixels = np.empty((len(images), hp, wp, 3), dtype=np.uint8)
        pixels[:] = PAD_VALUE
        for i, (im, _, _) in enumerate(resized):
            pixels[i, : im.shape[0], : im.shape[1]] = im
        return InputBatch(pixels, tuple(r[0].shape[:2] for r in resized),
                          tuple(np.asarray(im).shape[:2] for im in images), tuple((fx, fy) for _, fx, fy in resized))

    def forward(self, batch: InputBatch) -> tuple[list[ImageFields], float]:
        """The network on a batch: each image's decoded fields, and the network seconds per image."""
        stride = self.net.stride
        t0 = time.perf_counter()
        cifs, cafs = self.backend(batch.pixels)
        seconds = (time.perf_counter() - t0) / len(batch)
        out = []
        for i, ((h, w), (oh, ow), (fx, fy)) in enumerate(zip(batch.sizes, batch.originals, batch.factors)):
            gh, gw = -(-h // stride), -(-w // stride)
            out.append(ImageFields(cifs[i][:, :, :gh, :gw], cafs[i][:, :, :gh, :gw], fx, fy, ow, oh))
        return out, seconds

    def decode(self, fields: ImageFields) -> list[Annotation]:
        """The decoder's instances in network-input pixels (none where no CIF cell votes)."""
        if not votes_anywhere(fields.cif, self.decoder_config):
            return []
        decoder = CompositeFieldDecoder(self.model, self.net.stride, self.decoder_config)
        return decoder.decode(np.ascontiguousarray(fields.cif), np.ascontiguousarray(fields.caf))

    to_original = staticmethod(to_original)

    def zoom(self, image: np.ndarray, annotations: list[Annotation]) -> list[Annotation]:
        """The hand zoom stage on instances in original pixels (unchanged without a zoom network)."""
        if self.hand_zoom is None or not annotations:
            return annotations
        return self.hand_zoom.refine(image, annotations, self.model)

    # ---- composed ------------------------------------------------------------------------------
    def predict_arrays(self, images: Sequence[np.ndarray]) -> list[Prediction]:
        """Annotations for RGB uint8 arrays (H, W, 3), in each image's own pixel coordinates."""
        out: list[Prediction] = []
        for start in range(0, len(images), self.batch_size):
            chunk = images[start:start + self.batch_size]
            fields, t_net = self.forward(self.preprocess(chunk))
            for image, f in zip(chunk, fields):
                t1 = time.perf_counter()
                anns = self.to_original(self.decode(f), f.fx, f.fy)
                t2 = time.perf_counter()
                anns = self.zoom(np.asarray(image), anns)
                out.append(Prediction("", anns, f.width, f.height, None, t_net, t2 - t1, time.perf_counter() - t2))
        return out

    def predict_image(self, image: np.ndarray) -> list[Annotation]:
        """Annotations for one RGB uint8 array."""
        return self.predict_arrays([image])[0].annotations

    def predict_paths(self, paths: Iterable[str | Path]) -> Iterator[Prediction]:
        """Read and predict files in batches; unreadable files come back with `error` set."""
        pending: list[tuple[str, np.ndarray]] = []
        for path in paths:
            try:
                pending.append((str(path), read_image(path)))
            except ImageReadError as exc:
                yield Prediction(str(path), error=str(exc))
                continue
            if len(pending) >= self.batch_size:
                yield from self._flush(pending)
                pending = []
        if pending:
            yield from self._flush(pending)

    def _flush(self, pending: list[tuple[str, np.ndarray]]) -> Iterator[Prediction]:
        try:
            preds = self.predict_arrays([im for _, im in pending])
        except Exception as exc:  # a failure of one batch must not stop the others
            if len(pending) == 1:
                yield Prediction(pending[0][0], error=f"prediction failed: {type(exc).__name__}: {exc}")
                return
            for item in pending:
                yield from self._flush([item])
            return
        for (path, _), pred in zip(pending, preds):
            pred.source = path
            yield pred
