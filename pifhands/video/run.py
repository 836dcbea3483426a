"""The video loop: each frame through the predictor and the tracker, one JSON line per frame, and
optionally the annotated video.

A JSON line (one per frame read, frames with nothing found included) is the prediction record of
the frame (`annotations.prediction.ImageRecord`), each detection with its track ids::

    {"frame": 12, "timestamp": 0.4, "width": 640, "height": 480, "model": "hand-body-nzl",
     "annotations": [{"category_id": 1, "keypoints": [x, y, c, ...], "score": 0.71, "bbox": [x, y, w, h],
                      "model": "hand-body-nzl", "track_id": 3, "hands": {"left_hand": 7},
                      "pifhands_extra": {"scales": [...]}}]}

Nothing per frame is kept once its line is written, so memory stays flat over long runs
(`benchmarks/memory.py` measures it).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

from pifhands.annotations.prediction import DetectionRecord, ImageRecord, PredictionFile
from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel
from pifhands.video.frames import Frame, VideoSink
from pifhands.video.tracking import TrackerConfig, VideoTracker


@dataclass
class VideoSummary:
    """What a video run did: frames, seconds, frames per second, instances, tracks."""

    frames: int = 0
    seconds: float = 0.0
    instances: int = 0
    tracks: int = 0
    hand_tracks: int = 0
    failed_frames: int = 0

    @property
    def fps(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def frame_record(frame: Frame, annotations: Sequence[Annotation], ids: Sequence[int],
                 hand_ids: Sequence[dict[str, int]], model: KeypointModel, error: str | None = None) -> ImageRecord:
    """The prediction record of one frame (keypoints rounded to 0.01 px; non-finite values become misses),
    each detection with its track id and its hands' track ids."""
    h, w = frame.rgb.shape[:2]
    dets = [DetectionRecord.from_annotation(a, decimals=2, track_id=int(tid), hands=hands)
            for a, tid, hands in zip(annotations, ids, hand_ids)]
    return ImageRecord(detections=dets, frame=int(frame.index), timestamp=float(frame.timestamp), width=int(w),
                       height=int(h), model=model.name, error=error or None)


def predict_video(predictor: Any, frames: Iterable[Frame], jsonl: str | Path, video: VideoSink | None = None,
                  tracker_config: TrackerConfig = TrackerConfig(),
                  on_frame: Callable[[VideoSummary], None] | None = None) -> VideoSummary:
    """Predict and track every frame; write `jsonl` (one line per frame) and the annotated `video`.

    A frame whose prediction fails gets a line with no instances and an `error`; the tracker
    sees it as a frame with no detections. `on_frame` is called after each frame (progress).
    """
    from pifhands.viz.tracks import draw_tracks

    model = predictor.model
    tracker = VideoTracker(model, tracker_config)
    summary = VideoSummary()
    start = time.perf_counter()
    with open(jsonl, "w", encoding="utf-8") as out:
        for frame in frames:
            error = None
            try:
                annotations = predictor.predict_arrays([frame.rgb])[0].annotations
            except Exception as exc:  # one bad frame must not end a long run
                annotations, error = [], f"prediction failed: {type(exc).__name__}: {exc}"
                summary.failed_frames += 1
            ids, hand_ids = tracker.update(annotations)
            out.write(PredictionFile([frame_record(frame, annotations, ids, hand_ids, model, error)],
                                     "lines").to_text())
            summary.frames += 1
            summary.instances += len(annotations)
            summary.seconds = time.perf_counter() - start
            if video is not None:
                caption = f"frame {frame.index}  {summary.fps:.1f} fps"
                video.write(draw_tracks(frame.rgb, annotations, ids, hand_ids, model, caption))
            if on_frame is not None:
                on_frame(summary)
    summary.tracks = tracker.instances.next_id[0] - 1
    summary.hand_tracks = tracker.hands.next_id[0] - 1 if tracker.hands is not None else 0
    summary.seconds = time.perf_counter() - start
    return summary
