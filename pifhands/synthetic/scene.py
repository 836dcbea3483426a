"""The synthetic world: multi-person images of articulated people with ground truth for every model.

Every person has a full MPII body (16 joints) and two hands (21 joints each); the hand's
keypoint 0 (wrist) *is* the body's wrist. Scenes are deterministic for a seed. The keypoint
models `hand`, `hand-body-nzl` and `body-mpii` (or any model whose keypoint names are among
the body names, the hand names, or `left_`/`right_` + hand names) are read from
`pifhands.skeletons`, so their order is never hard-coded here.

Visibility v: 0 keypoint outside the image (coordinates kept as generated), 1 occluded,
2 visible. A keypoint is occluded when the pixel under it is covered by a *different part*
drawn later: another person (any part), or a hand other than the keypoint's own hand (for
hand keypoints: also the own body, e.g. the torso of a person seen from the back). The three
parts of a person are its body, its left hand and its right hand; the wrist belongs to its arm
and its hand. Self-occlusion within a part (finger over finger, arm over chest) is not marked.

Example::

    from dataclasses import replace
    from pifhands.synthetic.scene import PRESETS, generate_scene, scene_to_sample
    cfg = replace(PRESETS["bench"], people=(6, 6))
    scene = generate_scene(cfg, (cfg.val_seed, 0))
    sample = scene_to_sample(scene, "hand", image_id=1, file_name="000000.jpg")
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Iterator, Sequence

import numpy as np

from pifhands.skeletons import KeypointModel, get_model
from pifhands.annotations.sample import Annotation, Sample
from pifhands.synthetic.body import Figure, plan_scene
from pifhands.synthetic.config import BENCH, GENERATOR_VERSION, PRESETS, SceneConfig, get_preset
from pifhands.synthetic.render import (PART_BODY, PART_LEFT, PART_RIGHT, draw_body, draw_hand,
                                       finish, head_box, owner_id, render_background)

__all__ = ["SceneConfig", "PRESETS", "BENCH", "GENERATOR_VERSION", "Person", "Scene", "generate_scene",
           "scene_to_sample", "iter_samples", "overlap_stats", "get_preset",
           "MODELS", "HAND_SIZE_BINS"]

#: the keypoint models written by `pifhands.synthetic.writer.write_synthetic`
MODELS = ("hand", "hand-body-nzl", "body-mpii")
#: bin edges (px) of the hand size histogram in overlap_stats
HAND_SIZE_BINS = (0, 16, 24, 32, 48, 64, 96, 128, 192, 256, 100000)


@dataclass
class Person:
    """One person's ground truth: x, y in pixels, v in {0 outside, 1 occluded, 2 visible}.

    `body` (16, 3) in MPII order (the `body-mpii` model's order); `left_hand`, `right_hand`
    (21, 3) in the `hand` model's order; left is the person's left. `left_hand[0]` equals the
    body's left wrist (same coordinates and visibility), likewise on the right.
    `hand_size` is the nominal hand size (px) the person was drawn with; `depth` the drawing
    rank (0 drawn first, i.e. farthest); `head_box` (x1, y1, x2, y2) the drawn head's box
    (for PCKh; the layout writers of `pifhands.datasets.layouts` read it).
    """

    body: np.ndarray
    left_hand: np.ndarray
    right_hand: np.ndarray
    framing: str = "full"
    facing: str = "front"
    hand_size: float = 0.0
    depth: int = 0
    head_box: np.ndarray | None = None

    def hand(self, side: str) -> np.ndarray:
        """The (21, 3) keypoints of the 'left' or 'right' hand."""
        return self.left_hand if side == "left" else self.right_hand

    def keypoint_table(self) -> dict[str, np.ndarray]:
        """Every keypoint of this person by name: body names, 'left_'/'right_' + hand names."""
        table = {name: self.body[i] for i, name in enumerate(get_model("body-mpii").keypoints)}
        for side in ("left", "right"):
            hand = self.hand(side)
            for i, name in enumerate(get_model("hand").keypoints):
                table[f"{side}_{name}"] = hand[i]
        return table


@dataclass
class Scene:
    """A rendered image (H, W, 3) uint8 RGB with its people (in drawing order) and provenance.

    `owner` is the (H, W) uint16 owner-id buffer (0 background; person p: 1 + 3p body,
    2 + 3p left hand, 3 + 3p right hand).
    """

    image: np.ndarray
    people: list[Person]
    config: SceneConfig
    seed: Any
    owner: np.ndarray | None = None
    #: the planned people (poses with the hands' local depth), for the RGB-D world (`synthetic.depth`)
    figures: list[Figure] | None = None


def _seed_list(seed: int | Sequence[int]) -> list[int] | int:
    if isinstance(seed, (int, np.integer)):
        return int(seed)
    return [int(s) for s in seed]


def _visibility(figs: list[Figure], own: np.ndarray) -> list[Person]:
    h, w = own.shape
    body_names = get_model("body-mpii").keypoints
    wrist = (body_names.index("left_wrist"), body_names.index("right_wrist"))
    people = []
    for p, fig in enumerate(figs):
        body_id = owner_id(p, PART_BODY)
        hand_ids = (owner_id(p, PART_LEFT), owner_id(p, PART_RIGHT))
        hands = fig.hands[:, :21, :2].copy()
        hands[0, 0], hands[1, 0] = fig.body[wrist[0]], fig.body[wrist[1]]
        xy = np.concatenate([fig.body, hands[0], hands[1]])  # (58, 2)
        inside = (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)
        xi = np.clip(np.round(xy[:, 0]), 0, w - 1).astype(np.int64)
        yi = np.clip(np.round(xy[:, 1]), 0, h - 1).astype(np.int64)
        o = own[yi, xi].astype(np.int64)
        ok = o == 0
        ok[:16] |= o[:16] == body_id
        ok[16:37] |= o[16:37] == hand_ids[0]
        ok[37:] |= o[37:] == hand_ids[1]
        for k in range(2):  # the wrist belongs to its arm and its hand
            j = wrist[k]
            ok[j] |= (o[j] == hand_ids[k])
        v = np.where(inside, np.where(ok, 2.0, 1.0), 0.0)
        v[16], v[37] = v[wrist[0]], v[wrist[1]]
        kp = np.concatenate([xy, v[:, None]], axis=1)
        people.append(Person(body=kp[:16].copy(), left_hand=kp[16:37].copy(), right_hand=kp[37:].copy(),
                             framing=fig.framing, facing="front" if fig.facing > 0 else "back",
                             hand_size=round(float(fig.hand_size), 3), depth=p, head_box=head_box(fig)))
    return people


def generate_scene(config: SceneConfig, seed: int | Sequence[int]) -> Scene:
    """Render one scene; deterministic for (config, seed).

    The seed (an int or a tuple of ints, e.g. (base_seed, image_index)) seeds a
    `numpy.random.SeedSequence` whose three spawned children drive people, background and
    camera effects independently.
    """
    seq = np.random.SeedSequence(_seed_list(seed))
    people_rng, bg_rng, fx_rng = (np.random.default_rng(s) for s in seq.spawn(3))
    figs = plan_scene(people_rng, config)
    img = render_background(bg_rng, config)
    return paint_scene(figs, img, config, fx_rng, seed)


def paint_scene(figs: list[Figure], img: np.ndarray, config: SceneConfig, fx_rng: np.random.Generator,
                seed: object) -> Scene:
    """Draw the figures onto `img` (bodies, then the hands held in front), apply the camera effects."""
    own = np.zeros((config.height, config.width), np.uint16)
    for p, fig in enumerate(figs):
        draw_body(img, own, fig, p, with_hands=not fig.hands_front)
    for p, fig in enumerate(figs):
        if fig.hands_front:
            for side in fig.hand_order:
                draw_hand(img, own, fig, side, owner_id(p, PART_LEFT + side))
    image = finish(fx_rng, config, img)
    return Scene(image=image, people=_visibility(figs, own), config=config, seed=seed, owner=own, figures=figs)


def _instances(person: Person, km: KeypointModel) -> list[tuple[np.ndarray, dict[str, Any]]]:
    """Keypoint arrays of this person in model `km`: one per hand for hand-only models."""
    hand_names = get_model("hand").keypoints
    if all(name in hand_names for name in km.keypoints):
        out = []
        for side in ("left", "right"):
            hand = person.hand(side)
            idx = [hand_names.index(name) for name in km.keypoints]
            out.append((hand[idx], {"side": side}))
        return out
    table = person.keypoint_table()
    missing = [name for name in km.keypoints if name not in table]
    if missing:
        raise ValueError(f"the synthetic world has no keypoint {missing[0]!r} of model {km.name!r}")
    return [(np.stack([table[name] for name in km.keypoints]), {})]


def scene_to_sample(scene: Scene, model: str | KeypointModel, image_id: int, file_name: str) -> Sample:
    """The scene's ground truth in one keypoint model, as a Sample.

    Hand-only models (`hand`): two instances per person, `bbox` = the keypoint box of the
    labelled keypoints, `extra = {"side": "left"|"right", "person": p}`. Other models
    (`hand-body-nzl`, `body-mpii`): one instance per person, `extra = {"person": p, "framing": ...}`.
    Instances without a labelled keypoint (all outside the image) are skipped.
    """
    km = get_model(model)
    anns = []
    h, w = scene.image.shape[:2]
    for p, person in enumerate(scene.people):
        for kps, extra in _instances(person, km):
            if not (kps[:, 2] > 0).any():
                continue
            x, y = kps[:, 0], kps[:, 1]
            # joints out of frame keep their coordinates: bones to them stay association targets
            outside = (kps[:, 2] == 0) & ((x < 0) | (x > w - 1) | (y < 0) | (y > h - 1))
            ann = Annotation(model=km.name, keypoints=kps.copy(), extra={**extra, "person": p},
                             outside=outside)
            if "side" in extra:
                ann.bbox = ann.keypoint_box()
            else:
                ann.extra["framing"] = person.framing
            anns.append(ann)
    return Sample(image_id=int(image_id), file_name=file_name, width=w, height=h, model=km.name,
                  annotations=anns, source="synthetic", extra={"seed": _seed_list(scene.seed)})


def iter_samples(preset: str | SceneConfig, split: str, n: int, model: str | KeypointModel,
                 start: int = 0) -> Iterator[tuple[np.ndarray, Sample]]:
    """Yield (image RGB, Sample) for images start .. start + n - 1 of a split, without disk.

    Image i uses the seed (split base seed, i), image_id i + 1 and file name '%06d.jpg' % i,
    as in write_synthetic (whose JPEGs differ from these images by compression only).
    """
    cfg = get_preset(preset)
    base = cfg.split_seed(split)
    for i in range(start, start + n):
        scene = generate_scene(cfg, (base, i))
        yield scene.image, scene_to_sample(scene, model, image_id=i + 1, file_name=f"{i:06d}.jpg")


# ---- statistics ---------------------------------------------------------------------------------
def _box(kps: np.ndarray) -> np.ndarray | None:
    lab = kps[:, 2] > 0
    if not lab.any():
        return None
    xy = kps[lab, :2]
    return np.concatenate([xy.min(axis=0), xy.max(axis=0)])


def _intersect(boxes: np.ndarray) -> np.ndarray:
    """(N, N) bool: boxes (x0, y0, x1, y1) overlap with positive area (diagonal False)."""
    if len(boxes) == 0:
        return np.zeros((0, 0), bool)
    iw = np.minimum(boxes[:, None, 2], boxes[None, :, 2]) - np.maximum(boxes[:, None, 0], boxes[None, :, 0])
    ih = np.minimum(boxes[:, None, 3], boxes[None, :, 3]) - np.maximum(boxes[:, None, 1], boxes[None, :, 1])
    hit = (iw > 0) & (ih > 0)
    np.fill_diagonal(hit, False)
    return hit


def _image_boxes(people: Sequence[Person]) -> tuple[list[np.ndarray], list[np.ndarray], list[int], int, int]:
    """Person boxes, hand boxes with their owners, labelled and occluded keypoint counts of one image."""
    pboxes, hboxes, howner = [], [], []
    n_lab = n_occ = 0
    for k, person in enumerate(people):
        all_kp = np.concatenate([person.body, person.left_hand[1:], person.right_hand[1:]])
        n_lab += int((all_kp[:, 2] > 0).sum())
        n_occ += int((all_kp[:, 2] == 1).sum())
        box = _box(all_kp)
        if box is not None:
            pboxes.append(box)
        for hand in (person.left_hand, person.right_hand):
            hb = _box(hand)
            if hb is not None:
                hboxes.append(hb)
                howner.append(k)
    return pboxes, hboxes, howner, n_lab, n_occ


def overlap_stats(scenes: Iterable[Scene | Sequence[Person]]) -> dict[str, Any]:
    """Crowding statistics of scenes (or of per-image lists of people).

    - `people_overlap_share`: share of people whose person box (all labelled keypoints of
      body and hands) overlaps another person's box with positive area.
    - `hands_touching_share`: share of hands (with a labelled keypoint) whose keypoint box
      (labelled keypoints) overlaps another hand's box with positive area; any other hand
      counts, the same person's other hand included; `hands_touching_other_person_share`:
      the same with another person's hand only.
    - `hand_size_hist`: counts of hand sizes (longer side of the labelled keypoint box) in
      the bins HAND_SIZE_BINS; `hands_ge32_share`: share of hands of size >= 32 px.
    - `occluded_keypoint_share`: share of labelled keypoints (body and hands) with v = 1.
    """
    n_images = n_people = n_overlap = n_hands = n_touch = n_touch_other = 0
    n_lab = n_occ = 0
    sizes: list[float] = []
    people_hist: dict[int, int] = {}
    for scene in scenes:
        people = scene.people if isinstance(scene, Scene) else list(scene)
        n_images += 1
        pboxes, hboxes, howner, labelled, occluded = _image_boxes(people)
        n_lab += labelled
        n_occ += occluded
        sizes.extend(float(max(hb[2] - hb[0], hb[3] - hb[1])) for hb in hboxes)
        people_hist[len(pboxes)] = people_hist.get(len(pboxes), 0) + 1
        n_people += len(pboxes)
        n_hands += len(hboxes)
        n_overlap += int(_intersect(np.asarray(pboxes).reshape(-1, 4)).any(axis=1).sum())
        touch = _intersect(np.asarray(hboxes).reshape(-1, 4))
        owner = np.asarray(howner)
        n_touch += int(touch.any(axis=1).sum())
        n_touch_other += int((touch & (owner[:, None] != owner[None, :])).any(axis=1).sum())
    hist, _ = np.histogram(np.asarray(sizes), bins=np.asarray(HAND_SIZE_BINS, dtype=np.float64))
    size_arr = np.asarray(sizes)
    return {
        "images": n_images,
        "people": n_people,
        "hands": n_hands,
        "people_overlap_share": round(n_overlap / max(n_people, 1), 4),
        "hands_touching_share": round(n_touch / max(n_hands, 1), 4),
        "hands_touching_other_person_share": round(n_touch_other / max(n_hands, 1), 4),
        "occluded_keypoint_share": round(n_occ / max(n_lab, 1), 4),
        "hands_ge32_share": round(float((size_arr >= 32).mean()) if len(sizes) else 0.0, 4),
        "hand_size_median": round(float(np.median(size_arr)) if len(sizes) else 0.0, 2),
        "hand_size_bins": list(HAND_SIZE_BINS),
        "hand_size_hist": [int(c) for c in hist],
        "people_per_image": {str(k): people_hist[k] for k in sorted(people_hist)},
    }
