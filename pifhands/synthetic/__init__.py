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

The names below load their module on first use (the configuration needs no OpenCV: listing presets
stays cheap).
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it (imported on first use: the configuration needs no OpenCV)
_PUBLIC = {
    "GENERATOR_VERSION": "pifhands.synthetic.config",
    "PRESETS": "pifhands.synthetic.config",
    "SceneConfig": "pifhands.synthetic.config",
    "write_layout": "pifhands.synthetic.layouts",
    "generate_scene": "pifhands.synthetic.scene",
    "iter_samples": "pifhands.synthetic.scene",
    "scene_to_sample": "pifhands.synthetic.scene",
    "write_synthetic": "pifhands.synthetic.writer",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
