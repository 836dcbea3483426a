"""Frames in (a video file or a camera index, read with OpenCV) and an annotated video out."""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from pifhands.errors import UserError

#: file suffixes `pifhands predict` reads as videos
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")
#: codec by suffix of the annotated video (FourCC)
_CODECS = {".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".avi": "MJPG", ".mkv": "MJPG"}


@dataclass(frozen=True)
class Frame:
    """One frame: its index in the stream, its time (seconds from the start) and RGB pixels."""

    index: int
    timestamp: float
    rgb: np.ndarray


class FrameSource:
    """Frames of a video file or a camera (an int index), in order; `fps` is the stream's rate
    (0 where the source does not say), `frame_count` the file's frame count (0 for cameras)."""

    def __init__(self, source: str | Path | int, max_frames: int | None = None) -> None:
        self.source = source
        self.is_camera = isinstance(source, int)
        if not self.is_camera and not Path(source).is_file():
            raise UserError(f"video {source} does not exist")
        self.capture = cv2.VideoCapture(int(source) if self.is_camera else str(source))
        if not self.capture.isOpened():
            what = f"camera {source}" if self.is_camera else f"video {source}"
            raise UserError(f"OpenCV cannot open {what}" + ("" if self.is_camera else
                            " (an unknown container or codec?); convert it to MP4 (H.264) and try again"))
        fps = float(self.capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if np.isfinite(fps) and 0 < fps < 1000 else 0.0
        count = int(self.capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if not self.is_camera else 0
        self.frame_count = max(0, count)
        if max_frames is not None:
            self.frame_count = min(self.frame_count, max_frames) if self.frame_count else 0
        self.max_frames = max_frames

    def __iter__(self) -> Iterator[Frame]:
        start = time.monotonic()
        index = 0
        try:
            while self.max_frames is None or index < self.max_frames:
                ok, bgr = self.capture.read()
                if not ok or bgr is None:
                    break
                if self.is_camera:
                    stamp = time.monotonic() - start
                else:
                    # the container's time where it gives one, else index / fps (else the index)
                    ms = float(self.capture.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
                    if np.isfinite(ms) and (ms > 0 or index == 0):
                        stamp = ms / 1e3
                    else:
                        stamp = index / self.fps if self.fps else float(index)
                yield Frame(index, round(stamp, 6), cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                index += 1
        finally:
            self.capture.release()


class VideoSink:
    """An annotated video written frame by frame (codec by suffix: .mp4 mp4v, .avi MJPG)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in _CODECS:
            raise UserError(f"--video-output {self.path}: use one of {', '.join(sorted(_CODECS))}")
        if not self.path.parent.exists():
            raise UserError(f"the folder of --video-output {self.path} does not exist")
        self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*_CODECS[suffix]),
                                      float(fps or 15.0), size)
        if not self.writer.isOpened():
            raise UserError(f"OpenCV cannot write {self.path} with codec {_CODECS[suffix]}; try an .avi file")
        self.size = size
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        if (rgb.shape[1], rgb.shape[0]) != self.size:
            rgb = cv2.resize(rgb, self.size)
        self.writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        self.writer.release()
