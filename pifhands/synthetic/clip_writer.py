"""A synthetic clip on disk (`pifhands synth --video`): the frames of `clip.generate_clip` as a video
file, and their ground truth as JSON lines, one file per keypoint model.

Each line is a frame's record in the layout `pifhands predict VIDEO` writes
(`annotations.prediction.ImageRecord`: `frame`, `timestamp`, `width`, `height`, `model`,
`annotations`), the ground truth as detections of score 1 whose `track_id` is the person's
identity (the same in every frame): person p is track p in `hand-body-nzl` and `body-mpii`; in
`hand`, a person's left hand is track 2p and the right 2p + 1, the ids that the `hands` entry of a
person with hands gives them. Keypoints keep COCO visibility in the third value (2 visible,
1 occluded, 0 not labelled).

    >>> info = write_clip("clip.mp4", 30, preset="bench", progress=False)   # doctest: +SKIP
    >>> info["ground_truth"]["hand"]                                         # doctest: +SKIP
    PosixPath('clip.hand.jsonl')
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

from pifhands._util.atomic import write_text_atomic
from pifhands.annotations.prediction import DetectionRecord, ImageRecord, PredictionFile
from pifhands.errors import UserError
from pifhands.skeletons import get_model

#: codec by suffix (what OpenCV's builds write without extra libraries)
CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}
#: the keypoint models whose ground truth is written
CLIP_MODELS = ("hand", "hand-body-nzl", "body-mpii")


def ground_truth_path(video: str | Path, model: str) -> Path:
    """Where the ground truth of `model` goes: next to the clip, `<stem>.<model>.jsonl`."""
    video = Path(video)
    return video.with_name(f"{video.stem}.{model}.jsonl")


def _hand_track(person: int, side: str | None) -> int:
    return 2 * person + (1 if side == "right" else 0)


def frame_ground_truth(scene: Any, model: str, frame: int, fps: float) -> ImageRecord:
    """One frame's ground truth in `model` as a video frame's record, each instance tracked by its person."""
    from pifhands.synthetic.scene import scene_to_sample

    km = get_model(model)
    sample = scene_to_sample(scene, km, image_id=frame + 1, file_name=f"{frame:06d}.jpg")
    dets = []
    for ann in sample.annotations:
        person = int(ann.extra["person"])
        side = ann.extra.get("side")
        if side is not None:  # a hand-only model: one instance per hand
            track, hands = _hand_track(person, side), None
        else:
            track = person
            hands = {h.part: _hand_track(person, h.side) for h in km.hands()} or None
        dets.append(DetectionRecord.from_annotation(ann, decimals=2, track_id=track, hands=hands))
    h, w = scene.image.shape[:2]
    return ImageRecord(detections=dets, frame=frame, timestamp=round(frame / fps, 6), width=int(w), height=int(h),
                       model=km.name)


def write_clip(path: str | Path, n_frames: int, preset: str = "bench", split: str = "val", seed: int | None = None,
               fps: float = 15.0, models: Sequence[str] = CLIP_MODELS, progress: bool = True) -> dict[str, Any]:
    """Render a clip of `n_frames` frames and write it to `path` (codec by suffix, `CODECS`) with one
    JSON lines file of ground truth per model (`ground_truth_path`). Returns what was written."""
    import cv2
    from tqdm import tqdm

    from pifhands.synthetic.clip import ClipMotion, crossing_of, generate_clip
    from pifhands.synthetic.config import get_preset

    path = Path(path)
    if path.suffix.lower() not in CODECS:
        raise UserError(f"--video {path}: use one of {', '.join(sorted(CODECS))}")
    if not path.parent.is_dir():
        raise UserError(f"the folder of --video {path} does not exist")
    if n_frames < 1:
        raise UserError(f"--frames must be >= 1, got {n_frames}")
    if not fps > 0:
        raise UserError(f"--fps must be > 0, got {fps}")
    cfg = get_preset(preset)
    seed = cfg.split_seed(split) if seed is None else int(seed)
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    writer = cv2.VideoWriter(str(partial), cv2.VideoWriter_fourcc(*CODECS[path.suffix.lower()]), float(fps),
                             (cfg.width, cfg.height))
    if not writer.isOpened():
        raise UserError(f"OpenCV cannot write {path} with codec {CODECS[path.suffix.lower()]}; try an .avi file")
    lines: dict[str, list[ImageRecord]] = {m: [] for m in models}
    people = 0
    try:
        for t, scene in enumerate(tqdm(generate_clip(cfg, seed, n_frames), total=n_frames, desc="clip",
                                       unit="frame", disable=not progress)):
            writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
            people = len(scene.people)
            for m in models:
                lines[m].append(frame_ground_truth(scene, m, t, fps))
    except BaseException:
        writer.release()
        partial.unlink(missing_ok=True)
        raise
    writer.release()
    os.replace(partial, path)
    written = {}
    for m, records in lines.items():
        target = ground_truth_path(path, m)
        write_text_atomic(target, PredictionFile(records, layout="lines").to_text())
        written[m] = target
    crossing = crossing_of(cfg, seed, n_frames, ClipMotion())
    return {"video": path, "frames": n_frames, "fps": float(fps), "width": cfg.width, "height": cfg.height,
            "preset": preset, "split": split, "seed": seed, "ground_truth": written,
            "people": people,
            "instances": {m: sum(len(r.detections) for r in records) for m, records in lines.items()},
            "crossing": crossing}
