"""Synthetic video clips: the people of a scene moved and articulated over frames, with ground truth.

A clip starts from one planned scene (`plan_scene`, so bench people with bench statistics) and,
frame by frame, moves every person along a straight drift, swings each hand about its wrist
(a rotation of the whole hand, a different phase per hand) and moves each wrist on a small
ellipse (the elbow following half way). With `cross_hands`, the two hands of different people
that start closest (wrists in the image) swap places over the clip along straight lines: they cross at mid-clip,
the case a tracker must keep apart. Each frame is rendered like a still scene (background
drawn once, camera effects per frame) and comes with its `Person` ground truth, so identities
are known: person p keeps index p in every frame.

    >>> frames = list(generate_clip(replace(BENCH, people=(2, 2)), seed=3, n_frames=30))   # doctest: +SKIP
    >>> frames[0].image.shape, len(frames[0].people)                                       # doctest: +SKIP
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from pifhands.skeletons import get_model
from pifhands.synthetic.body import Figure, plan_scene
from pifhands.synthetic.config import SceneConfig
from pifhands.synthetic.render import render_background
from pifhands.synthetic.scene import Scene, _seed_list, paint_scene


@dataclass(frozen=True)
class ClipMotion:
    """How people move in a clip (pixels and radians per frame unless stated)."""

    drift: float = 1.0            # largest person speed (px / frame)
    hand_swing: float = 0.5       # amplitude of the hand's rotation about its wrist (rad)
    wrist_circle: float = 12.0    # radius of the wrist's ellipse (px)
    period: float = 24.0          # frames per swing / circle
    cross_hands: bool = True      # two hands of different people swap places over the clip


@dataclass
class ClipPlan:
    """The planned people of frame 0 and each one's motion (internal to `generate_clip`)."""

    figures: list[Figure]
    velocity: np.ndarray          # (P, 2) px / frame
    phase: np.ndarray             # (P, 2) per hand
    crossing: tuple[tuple[int, int], tuple[int, int]] | None   # ((person, side), (person, side))
    n_frames: int


def _body_index(name: str) -> int:
    return get_model("body-mpii").keypoints.index(name)


def plan_clip(rng: np.random.Generator, config: SceneConfig, n_frames: int, motion: ClipMotion) -> ClipPlan:
    """Plan the scene and draw each person's drift and hand phases; pick the two hands that cross."""
    figs = plan_scene(rng, config)
    angle = rng.uniform(0, 2 * np.pi, len(figs))
    speed = rng.uniform(0.3, 1.0, len(figs)) * motion.drift
    velocity = np.stack([np.cos(angle), np.sin(angle)], axis=1) * speed[:, None]
    phase = rng.uniform(0, 2 * np.pi, (len(figs), 2))
    crossing = None
    if motion.cross_hands and len(figs) >= 2:
        wrists = np.array([[f.hands[s, 0, :2] for s in (0, 1)] for f in figs])        # (P, 2, 2)
        d = np.linalg.norm(wrists[:, None, :, None] - wrists[None, :, None, :], axis=-1)  # (P, P, 2, 2)
        same = np.eye(len(figs), dtype=bool)[:, :, None, None]
        inside = ((wrists >= 0) & (wrists <= np.array([config.width - 1, config.height - 1]))).all(axis=-1)  # (P, 2)
        d = np.where(same | ~inside[:, None, :, None] | ~inside[None, :, None, :], np.inf, d)
        if np.isfinite(d).any():
            a, b, sa, sb = np.unravel_index(int(np.argmin(d)), d.shape)
            crossing = ((int(a), int(sa)), (int(b), int(sb)))
    return ClipPlan(figs, velocity, phase, crossing, n_frames)


def _rotate_about(points: np.ndarray, centre: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    xy = points[:, :2] - centre
    out = points.copy()
    out[:, 0] = centre[0] + c * xy[:, 0] - s * xy[:, 1]
    out[:, 1] = centre[1] + s * xy[:, 0] + c * xy[:, 1]
    return out


def figures_at(plan: ClipPlan, t: int, motion: ClipMotion) -> list[Figure]:
    """The people of frame t: drifted, hands swung and moved (copies; the plan is unchanged)."""
    wrist_names = ("left_wrist", "right_wrist")
    elbow_names = ("left_elbow", "right_elbow")
    out = []
    moves = np.zeros((len(plan.figures), 2, 2))                     # wrist displacement per person and hand
    w = 2 * np.pi * t / motion.period
    moves[:] = motion.wrist_circle * np.stack([np.cos(w + plan.phase), 0.6 * np.sin(w + plan.phase)], axis=-1)
    if plan.crossing is not None:
        (a, sa), (b, sb) = plan.crossing
        start_a, start_b = plan.figures[a].hands[sa, 0, :2], plan.figures[b].hands[sb, 0, :2]
        f = t / max(1, plan.n_frames - 1)
        # straight paths that swap the two wrists, offset sideways so that the hands pass each other
        side = np.array([-(start_b - start_a)[1], (start_b - start_a)[0]])
        side = 0.15 * side * np.sin(np.pi * f)
        moves[a, sa] = (start_b - start_a) * f + side - plan.velocity[a] * t
        moves[b, sb] = (start_a - start_b) * f - side - plan.velocity[b] * t
    for p, fig in enumerate(plan.figures):
        g = copy.deepcopy(fig)
        shift = plan.velocity[p] * t
        g.body = g.body + shift
        g.hands = g.hands.copy()
        g.hands[:, :, :2] += shift
        for s in (0, 1):
            wrist = _body_index(wrist_names[s])
            g.body[wrist] += moves[p, s]
            g.body[_body_index(elbow_names[s])] += 0.5 * moves[p, s]
            g.hands[s, :, :2] += moves[p, s]
            swing = motion.hand_swing * np.sin(w + plan.phase[p, s] + 1.0)
            g.hands[s] = _rotate_about(g.hands[s], g.hands[s, 0, :2], swing)
        out.append(g)
    return out


def render_frame(figs: list[Figure], background: np.ndarray, config: SceneConfig, rng: np.random.Generator,
                 seed: object) -> Scene:
    """One frame drawn like `generate_scene` draws a still: bodies, hands in front, camera effects."""
    return paint_scene(figs, background.copy(), config, rng, seed)


def generate_clip(config: SceneConfig, seed: int, n_frames: int, motion: ClipMotion = ClipMotion()
                  ) -> Iterator[Scene]:
    """The frames of a clip (deterministic for config, seed, n_frames and motion), one `Scene` each."""
    seq = np.random.SeedSequence(_seed_list(seed))
    people_rng, bg_rng, fx_seed = seq.spawn(3)
    plan = plan_clip(np.random.default_rng(people_rng), config, n_frames, motion)
    background = render_background(np.random.default_rng(bg_rng), config)
    for t in range(n_frames):
        figs = figures_at(plan, t, motion)
        rng = np.random.default_rng([int(fx_seed.generate_state(1)[0]), t])
        yield render_frame(figs, background, config, rng, (seed, t))


def crossing_of(config: SceneConfig, seed: int, n_frames: int, motion: ClipMotion = ClipMotion()
                ) -> tuple[tuple[int, int], tuple[int, int]] | None:
    """The ((person, side), (person, side)) of the hands that cross in this clip (side 0 left, 1 right)."""
    seq = np.random.SeedSequence(_seed_list(seed))
    return plan_clip(np.random.default_rng(seq.spawn(3)[0]), config, n_frames, motion).crossing
