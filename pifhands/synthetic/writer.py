"""Writing the synthetic world to disk: JPEG images, COCO-style annotations, `scene_info.json`.

Images are rendered in worker processes (`pifhands.synthetic.parallel`) and every file is
written atomically; `scene_info.json` is written last and is the set's completion marker
(`is_complete`): a set whose writing was interrupted has none and is never taken as complete,
and one whose annotation files were cut off later (their sizes are in the marker) is not either.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.annotations.sample import Sample, samples_to_coco
from pifhands.synthetic.config import GENERATOR_VERSION, PRESETS, SceneConfig, get_preset
from pifhands.synthetic.parallel import render_map
from pifhands.synthetic.scene import MODELS, Person, Scene, generate_scene, overlap_stats, scene_to_sample

__all__ = ["INFO_FILE", "encode_jpeg", "encode_png", "draw_scene", "preset_name", "write_synthetic", "is_complete"]

#: the summary of a written set, written last: its presence marks a complete set
INFO_FILE = "scene_info.json"


def encode_jpeg(image_rgb: np.ndarray, quality: int) -> bytes:
    """JPEG bytes of an RGB image (deterministic for the same input and OpenCV build)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality), cv2.IMWRITE_JPEG_OPTIMIZE, 0])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def encode_png(image_rgb: np.ndarray) -> bytes:
    """PNG bytes of an RGB image (OpenCV's default compression)."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def draw_scene(scene: Scene, sample_models: Sequence[str] = ("body-mpii", "hand")) -> np.ndarray:
    """An RGB overlay of the scene with the skeletons of the given models drawn."""
    from pifhands.viz.draw import draw_annotations

    out = scene.image
    for m in sample_models:
        sample = scene_to_sample(scene, m, 0, "")
        out = draw_annotations(out, sample.annotations, m, mark_occluded=True)
    return out


def preset_name(preset: str | SceneConfig, cfg: SceneConfig) -> str:
    """The name recorded for a preset: its own, the name of an equal preset, or 'custom'."""
    if isinstance(preset, str):
        return preset
    return next((k for k, v in PRESETS.items() if v == cfg), "custom")


@dataclass(frozen=True)
class _ImageTask:
    """One image of a COCO-style set, as handed to a render worker."""

    config: SceneConfig
    base_seed: int
    index: int
    out_dir: str
    overlay: bool


@dataclass
class _ImageResult:
    samples: dict[str, Sample]  # by keypoint model
    people: list[Person]


def _render_image(task: _ImageTask) -> _ImageResult:
    """Render image `task.index`, write its JPEG (and overlay) atomically, return its ground truth."""
    scene = generate_scene(task.config, (task.base_seed, task.index))
    out, name = Path(task.out_dir), f"{task.index:06d}.jpg"
    write_bytes_atomic(out / "images" / name, encode_jpeg(scene.image, task.config.jpeg_quality))
    if task.overlay:
        write_bytes_atomic(out / "overlays" / f"{task.index:06d}.png", encode_png(draw_scene(scene)))
    samples = {m: scene_to_sample(scene, m, image_id=task.index + 1, file_name=name) for m in MODELS}
    return _ImageResult(samples=samples, people=scene.people)


def _prepare_folder(out: Path, draw: int) -> None:
    """Create the folders; drop an earlier set's completion marker before anything is rewritten."""
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "annotations").mkdir(parents=True, exist_ok=True)
    if draw:
        (out / "overlays").mkdir(parents=True, exist_ok=True)
    (out / INFO_FILE).unlink(missing_ok=True)


def _write_annotations(out: Path, results: list[_ImageResult]) -> tuple[dict[str, int], dict[str, int]]:
    """annotations/<model>.json for every model (atomically); the instance count and byte size of each."""
    counts, sizes = {}, {}
    for m in MODELS:
        data = samples_to_coco([r.samples[m] for r in results], m)
        text = json.dumps(data, separators=(",", ":"))
        write_text_atomic(out / "annotations" / f"{m}.json", text)
        counts[m] = len(data["annotations"])
        sizes[m] = len(text.encode("utf-8"))
    return counts, sizes


def write_synthetic(out_dir: str | Path, n_images: int, seed: int | None = None,
                    preset: str | SceneConfig = "default", split: str = "val", *,
                    draw: int = 0, progress: bool = False, workers: int | None = None) -> dict[str, Any]:
    """Write a synthetic data set to `out_dir` and return its summary (also `scene_info.json`).

    Layout: `images/%06d.jpg` (image i, seed (seed, i), image_id i + 1),
    `annotations/{hand,hand-body-nzl,body-mpii}.json` (COCO style, file names relative to
    `images/`), `scene_info.json` (preset values, seeds, statistics; written last) and, with
    `draw` K > 0, `overlays/%06d.png` for the first K images. `seed` defaults to the preset's
    seed of `split`. `workers` render processes (None: one per CPU; 1: in this process);
    `progress` shows a progress bar. Same arguments give byte-identical files, whatever `workers`.
    """
    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    out = Path(out_dir)
    _prepare_folder(out, draw)
    tasks = [_ImageTask(cfg, base, i, str(out), i < draw) for i in range(n_images)]
    results = list(render_map(_render_image, tasks, workers, progress=progress, desc="synth"))
    counts, sizes = _write_annotations(out, results)
    info = {
        "generator_version": GENERATOR_VERSION,
        "layout": "coco",
        "preset": preset_name(preset, cfg),
        "config": cfg.to_dict(),
        "split": split,
        "seed": base,
        "images": n_images,
        "instances": counts,
        "annotation_bytes": sizes,
        "stats": overlap_stats(r.people for r in results),
    }
    write_text_atomic(out / INFO_FILE, json.dumps(info, indent=1, sort_keys=True))
    return info


def is_complete(out_dir: str | Path, n_images: int, seed: int | None = None,
                preset: str | SceneConfig = "default", split: str = "val") -> bool:
    """Whether `out_dir` holds the finished set `write_synthetic` writes for these arguments.

    True only when its completion marker (`scene_info.json`) names this generator version,
    world, split, seed and image count, and every annotation file is there and whole (the size
    the marker records): a cut-off or damaged file makes the set incomplete, so it is rendered again.
    """
    out = Path(out_dir)
    try:
        info = json.loads((out / INFO_FILE).read_text())
    except (OSError, ValueError):
        return False
    cfg = get_preset(preset)
    wanted = {"generator_version": GENERATOR_VERSION, "layout": "coco", "config": cfg.to_dict(),
              "split": split, "seed": cfg.split_seed(split) if seed is None else int(seed), "images": n_images}
    if any(info.get(k) != v for k, v in wanted.items()):
        return False
    return all(_annotation_file_whole(out / "annotations" / f"{m}.json", (info.get("annotation_bytes") or {}).get(m))
               for m in MODELS)


def _annotation_file_whole(path: Path, size: int | None) -> bool:
    """Whether an annotation file is there and whole: its recorded size, or (sets written before
    sizes were recorded) it parses as JSON. A file cut off or damaged after the set was written fails."""
    try:
        if size is not None:
            return path.stat().st_size == int(size) and _ends_like_json(path)
        json.loads(path.read_text())
        return True
    except (OSError, ValueError, TypeError):
        return False


def _ends_like_json(path: Path) -> bool:
    """The file's last byte closes a JSON object (a cheap check against zero-filled tails)."""
    with open(path, "rb") as fh:
        fh.seek(-1, 2)
        return fh.read(1) == b"}"
