"""The synthetic world: multi-person images of articulated people, with exact ground truth.

Every person has a full MPII body (16 joints) and two articulated hands (21 joints each),
drawn with OpenCV over textured backgrounds, lit, blurred and noised; visibility (outside,
occluded, visible) is read from an owner buffer drawn with the same shapes. A scene depends
only on its config and seed, so any image of a set can be rendered on its own, in any process.
The ground truth comes in any keypoint model whose names the world knows (`hand`,
`hand-body-nzl`, `body-mpii`, ...).

Presets (`PRESETS`): `default`; `bench`, frozen for the benchmarks; `sign`, one large signer per
image; `crowd`, crowds of small full-body people. A `SceneConfig` changes any value
(`dataclasses.replace`). `GENERATOR_VERSION` changes whenever the images for a config and
seed do, so caches keyed by it never serve stale images.

Modules: `config` (SceneConfig, presets), `body` and `hand` (poses), `render` (drawing),
`scene` (one scene and its ground truth, statistics), `writer` (COCO-style sets on disk),
`layouts` (the same scenes in the real datasets' layouts), `parallel` (worker processes).

Example::

    from dataclasses import replace
    from pifhands.synthetic import PRESETS, generate_scene, scene_to_sample, write_synthetic

    cfg = replace(PRESETS["bench"], people=(6, 6))
    scene = generate_scene(cfg, (cfg.val_seed, 0))
    sample = scene_to_sample(scene, "hand", image_id=1, file_name="000000.jpg")
    info = write_synthetic("out/bench-val", 200, preset="bench", split="val", progress=True)

Only the configuration is imported eagerly (no OpenCV: listing presets stays cheap); the
other names load their module on first use.
"""
from __future__ import annotations

from importlib import import_module
from typing import Any

from pifhands.synthetic.config import GENERATOR_VERSION, PRESETS, SceneConfig

__all__ = ["GENERATOR_VERSION", "PRESETS", "SceneConfig", "generate_scene", "scene_to_sample", "iter_samples",
           "write_synthetic", "write_layout"]

#: the public names that live in modules importing OpenCV, loaded on first use
_LAZY = {
    "generate_scene": "pifhands.synthetic.scene",
    "scene_to_sample": "pifhands.synthetic.scene",
    "iter_samples": "pifhands.synthetic.scene",
    "write_synthetic": "pifhands.synthetic.writer",
    "write_layout": "pifhands.synthetic.layouts",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
