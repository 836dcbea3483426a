"""The zoom stage at prediction time, and its place in a checkpoint.

`HandZoom.refine(image, annotations, model)` takes the scene network's instances in original
image pixels and, for every hand of the model (`KeypointModel.hands()`):
1. boxes the hand: the square around its found joints (at least `min_scene_joints` with
   confidence > 0, or two when its size is known), widened to the side expected from its forearm
   or from the instance's scale (`expected_side`: a scene network finds few of a small hand's
   joints, and their spread was a third of the hand's side in the bench world); with only the
   wrist and the elbow found, a square of that side beyond the wrist; else leaves the hand;
2. cuts the crop, runs the zoom network, maps its joints back to the image; with `passes` 2 (the
   default) the box is made again from those joints and the crop cut again (`--zoom-passes N`);
3. merges: each joint takes the zoom network's position and confidence where its confidence is
   higher than the scene network's (a joint the scene network never reached has confidence 0).
The instance keeps its identity (a `hand-body-nzl` person keeps both hands, arms and shoulders);
its score becomes `score` (`scene`, `zoom`: the mean keypoint confidence, or `product`: their
geometric mean). Fragments of one hand become the same hand once zoomed: an instance that holds
nothing but one hand whose box overlaps (IoU > `nms_iou`) the same hand of a stronger instance
is dropped (`suppress_duplicates`; the hand OKS sigmas are too tight to find such duplicates).

The zoom network is a `hand-zoom` artefact (`pifhands._util.artefact`): a file of its own
(`save_zoom`, `HandZoom.from_file`) and, in a run's last.pt, the checkpoint's entry `hand_zoom`
(`zoom_state`) beside the scene network's own entries; `HandZoom.from_checkpoint` reads it back
(None when there is none).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from pifhands._util.artefact import KINDS, artefact_dict, artefact_from_dict, read_artefact, write_artefact
from pifhands.annotations.handbox import estimate_hand_box
from pifhands.errors import UserError
from pifhands.annotations.sample import Annotation
from pifhands.handzoom import crops
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.network import HandZoomNet, build_from_meta, zoom_meta
from pifhands.skeletons import KeypointModel
from pifhands.skeletons.anatomy import Hand

KIND = "hand-zoom"
FORMAT = "pifhands-" + KIND
FORMAT_VERSION = KINDS[KIND].version
FOREARM_BOX_TO_JOINT_BOX = 0.6  # the forearm box (1.6 forearms) is looser than a hand's joints


def _zoom_payload(net: HandZoomNet) -> dict[str, Any]:
    return {"state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()}}


def zoom_state(net: HandZoomNet, **info: Any) -> dict[str, Any]:
    """The checkpoint entry of a zoom network: a hand-zoom artefact's dict (tensors and JSON-able meta only)."""
    return artefact_dict(KIND, {**zoom_meta(net), **info}, _zoom_payload(net))


def save_zoom(path: str | Path, net: HandZoomNet, **info: Any) -> None:
    """Write a zoom network to its own file (`hand_zoom.pt`), atomically."""
    write_artefact(path, KIND, {**zoom_meta(net), **info}, _zoom_payload(net))


class HandZoom:
    """A trained zoom network and the rule that merges its joints into scene instances."""

    def __init__(self, net: HandZoomNet, device: str = "cpu", sizes: Mapping[str, float] | None = None,
                 **overrides: Any) -> None:
        self.net = net.to(device).eval()
        self.device = torch.device(device)
        self.config: ZoomConfig = replace(net.config, **overrides) if overrides else net.config
        #: hand box side per instance scale / per forearm, measured on the training records
        self.sizes: dict[str, float] = dict(sizes or {})
        self.seconds = 0.0  # zoom time spent since creation (network and crops)

    @classmethod
    def from_state(cls, state: Mapping[str, Any], device: str = "cpu",
                   source: str = "the checkpoint's hand zoom entry", **overrides: Any) -> "HandZoom":
        """A zoom network from its artefact dict (a hand_zoom.pt file's contents or a checkpoint's entry)."""
        try:
            art = artefact_from_dict(state, KIND, source)
        except UserError as exc:
            raise UserError(f"{exc}; predict with --no-hand-zoom or train the zoom network again") from None
        return cls._from_artefact(art.meta, art.payload, device, source, **overrides)

    @classmethod
    def _from_artefact(cls, meta: Mapping[str, Any], payload: Mapping[str, Any], device: str, source: str,
                       **overrides: Any) -> "HandZoom":
        try:
            net = build_from_meta(dict(meta))
            net.load_state_dict(payload["state_dict"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise UserError(f"{source} is damaged ({type(exc).__name__}: "
                            f"{str(exc).splitlines()[0][:160] if str(exc) else 'missing data'}); "
                            "predict with --no-hand-zoom or train the zoom network again") from None
        sizes = meta.get("sizes")
        return cls(net, device, sizes=sizes if isinstance(sizes, Mapping) else None, **overrides)

    @classmethod
    def from_checkpoint(cls, data: Mapping[str, Any], device: str = "cpu", **overrides: Any) -> "HandZoom | None":
        """The zoom network of a checkpoint's contents (`read_checkpoint`), None when it has none."""
        state = data.get("hand_zoom")
        return None if state is None else cls.from_state(state, device, **overrides)

    @classmethod
    def from_file(cls, path: str | Path, device: str = "cpu", **overrides: Any) -> "HandZoom":
        """The zoom network of a file: a hand_zoom.pt, or a checkpoint holding one (a run's last.pt)."""
        art = read_artefact(path, (KIND, "checkpoint"))
        if art.kind == KIND:
            return cls._from_artefact(art.meta, art.payload, device, str(path), **overrides)
        if art.payload.get("hand_zoom") is None:
            raise UserError(f"{path} is a pose checkpoint without a hand zoom network; give the run's "
                            "hand_zoom.pt or a last.pt trained with the zoom stage")
        return cls.from_state(art.payload["hand_zoom"], device, f"{path}: its hand zoom entry", **overrides)

    # ---- the network on squares ---------------------------------------------------------------
    def estimate(self, image: np.ndarray, squares: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joints (N, 21, 2) in image pixels and confidences (N, 21) of the hands in `squares`."""
        cfg = self.config
        m = crops.crop_matrices(squares, cfg.crop_size, cfg.box_fraction)
        batch = crops.cut(image, m, cfg.crop_size)
        with torch.no_grad():
            x = torch.from_numpy(batch).to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
            out = self.net(x)
            xy_t, conf_t = out["xy"], torch.sigmoid(out["visible"])
            if cfg.flip_test:
                xy_t, conf_t = self._with_mirror(x, out)
        xy = xy_t.cpu().numpy().astype(np.float64)
        conf = conf_t.cpu().numpy().astype(np.float64)
        return crops.apply(crops.invert(m), xy), conf

    def _with_mirror(self, x: torch.Tensor, out: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Joints and confidences from each crop's heatmaps averaged with its mirror image's
        (mirrored back: the cell grid is symmetric about the crop's centre)."""
        cfg = self.config
        n = cfg.crop_size // cfg.heatmap_stride
        mirrored = self.net(x.flip(-1))
        b, j, _ = out["log_p"].shape
        back = mirrored["log_p"].reshape(b, j, n, n).flip(-1).reshape(b, j, n * n)
        xy = self.net.joints(torch.logaddexp(out["log_p"], back) - math.log(2.0))
        conf = 0.5 * (torch.sigmoid(out["visible"]) + torch.sigmoid(mirrored["visible"]))
        return xy, conf

    def expected_side(self, ann: Annotation, group: Hand, sigmas: np.ndarray) -> float | None:
        """The hand's box side from its forearm (wrist and elbow found) or from the instance's
        scale (the decoder's per-joint CIF scales over the model's sigmas), by the ratios measured
        on the training records; None when neither is known."""
        kp = ann.keypoints
        found = (kp[:, 2] > 0) & np.isfinite(kp[:, :2]).all(axis=1)
        wrist = group.joints[0]
        if (group.elbow is not None and found[wrist] and found[group.elbow] and "side_per_forearm" in self.sizes):
            forearm = float(np.linalg.norm(kp[wrist, :2] - kp[group.elbow, :2]))
            if forearm > 0:
                return self.sizes["side_per_forearm"] * forearm
        scales = np.asarray(ann.extra.get("scales", []), dtype=np.float64)
        if "side_per_scale" in self.sizes and len(scales) == len(kp):
            use = found & (scales > 0) & (sigmas > 0)
            if use.any():
                return self.sizes["side_per_scale"] * float(np.median(scales[use] / sigmas[use]))
        return None

    def _square(self, ann: Annotation, group: Hand, sigmas: np.ndarray) -> np.ndarray | None:
        """(cx, cy, side) of the crop box of one hand of an instance, or None (left as it is).

        The box of the found joints, widened to the expected side where few joints span less than
        it; with only the wrist (and the elbow) found, a square of the expected side beyond the
        wrist along the forearm (`annotations/handbox.py` without measured ratios)."""
        cfg = self.config
        kp = ann.keypoints
        hand = kp[group.index]
        found = (hand[:, 2] > 0) & np.isfinite(hand[:, :2]).all(axis=1)
        expected = self.expected_side(ann, group, sigmas)
        elbow_found = group.elbow is not None and kp[group.elbow, 2] > 0 and np.isfinite(kp[group.elbow, :2]).all()
        if found.sum() >= cfg.min_scene_joints or (found.sum() >= 2 and expected is not None):
            sq = crops.joint_square(hand[:, :2], found, cfg.min_box_side)
            if expected is not None and expected > sq[2]:
                sq[2] = expected
            return sq
        if found[0] and elbow_found:
            wrist, elbow = hand[0, :2], kp[group.elbow, :2]
            if expected is None:
                x, y, w, _ = estimate_hand_box(wrist, elbow)
                return np.array([x + w / 2, y + w / 2, max(w * FOREARM_BOX_TO_JOINT_BOX, cfg.min_box_side)])
            direction = (wrist - elbow) / max(float(np.linalg.norm(wrist - elbow)), 1e-6)
            centre = wrist + 0.5 * expected * direction
            return np.array([centre[0], centre[1], max(expected, cfg.min_box_side)])
        return None

    def refine(self, image: np.ndarray, annotations: Sequence[Annotation], model: KeypointModel) -> list[Annotation]:
        """The instances with their hands re-estimated (see the module docstring)."""
        t0 = time.perf_counter()
        groups = model.hands()
        sigmas = model.sigmas_array()
        cfg = self.config
        jobs, squares = [], []
        for i, ann in enumerate(annotations):
            for g in groups:
                sq = self._square(ann, g, sigmas)
                if sq is not None:
                    jobs.append((i, g))
                    squares.append(sq)
        out = [Annotation(a.model, a.keypoints.copy(), a.known, a.score, None, None, a.iscrowd, dict(a.extra))
               for a in annotations]
        if jobs:
            sq = np.array(squares)
            for _ in range(cfg.passes):
                xy, conf = self.estimate(image, sq)
                sq = np.array([crops.joint_square(j, np.ones(len(j), bool), cfg.min_box_side) for j in xy])
            for (i, g), j_xy, j_conf in zip(jobs, xy, conf):
                kp = out[i].keypoints
                take = j_conf > kp[g.index, 2]
                idx = g.index[take]
                kp[idx, :2] = j_xy[take]
                kp[idx, 2] = j_conf[take]
            for i in sorted({i for i, _ in jobs}):
                zoom_score = float(np.mean(out[i].keypoints[:, 2]))
                if cfg.score == "zoom":
                    out[i].score = zoom_score
                elif cfg.score == "product":
                    out[i].score = float(np.sqrt(max(out[i].score, 0.0) * zoom_score))
                out[i].extra["hand_zoom"] = True
            out = suppress_duplicates(out, model, cfg.nms_iou)
        self.seconds += time.perf_counter() - t0
        return out


def _hand_box(kp: np.ndarray) -> np.ndarray | None:
    found = kp[:, 2] > 0
    if found.sum() < 2:
        return None
    lo, hi = kp[found, :2].min(axis=0), kp[found, :2].max(axis=0)
    return np.concatenate([lo, hi])


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two (x0, y0, x1, y1) boxes."""
    w = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    h = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = w * h
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def suppress_duplicates(annotations: list[Annotation], model: KeypointModel, threshold: float) -> list[Annotation]:
    """Greedy by score: drop an instance that holds nothing but one hand (found joints of one hand
    group only) when that hand's box overlaps the same group's hand of a kept, stronger instance
    by more than `threshold` IoU (1.0: keep everything). Best first."""
    order = sorted(range(len(annotations)), key=lambda i: -annotations[i].score)
    if threshold >= 1.0 or len(annotations) < 2:
        return [annotations[i] for i in order]
    groups = model.hands()
    boxes = [[_hand_box(annotations[i].keypoints[g.index]) for g in groups] for i in range(len(annotations))]
    kept: list[int] = []
    for i in order:
        found = annotations[i].keypoints[:, 2] > 0
        only = [gi for gi, g in enumerate(groups) if found.any() and found[g.index].sum() == found.sum()]
        duplicate = False
        if only and boxes[i][only[0]] is not None:
            gi = only[0]
            duplicate = any(boxes[k][gi] is not None and box_iou(boxes[k][gi], boxes[i][gi]) > threshold for k in kept)
        if not duplicate:
            kept.append(i)
    return [annotations[i] for i in kept]
