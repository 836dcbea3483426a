"""`pifhands predict VIDEO` and `pifhands predict --camera N`: the video path of the predict command."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pifhands._util.outputs_guard import claim_outputs
from pifhands.cli.common import command_inputs, positive_int, print_table
from pifhands.errors import UserError


def add_video_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("video", "a video file as the path (.mp4, .avi, ...) or --camera: one JSON line per "
                                      "frame with track ids")
    g.add_argument("--camera", type=int, default=None, metavar="INDEX",
                   help="read frames from this camera (0: the first)")
    g.add_argument("--video-output", metavar="FILE", help="also write the annotated video (.mp4 or .avi)")
    g.add_argument("--jsonl", metavar="FILE", help="the JSON-lines file (default: <json folder>/<video name>.jsonl)")
    g.add_argument("--max-frames", type=positive_int, default=None, help="stop after this many frames")


def _unhonoured_flags(args: argparse.Namespace) -> list[str]:
    """The predict flags given that the video path cannot honour (each compared with its default)."""
    from pifhands.depth.config import LiftConfig

    defaults = (("depth", "--depth", None), ("intrinsics", "--intrinsics", None),
                ("depth_statistic", "--depth-statistic", LiftConfig.statistic),
                ("depth_window", "--depth-window", LiftConfig.window),
                ("no_surface_correction", "--no-surface-correction", False),
                ("surface_fit", "--surface-fit", "sphere"),
                ("prior_front_mm", "--prior-front-mm", LiftConfig.prior_front_mm),
                ("lifter", "--lifter", None), ("lifter_side", "--lifter-side", "right"),
                ("hand_length_mm", "--hand-length-mm", None), ("image_output", "--image-output", None),
                ("batch_size", "--batch-size", 1))
    return [flag for dest, flag, default in defaults if hasattr(args, dest) and getattr(args, dest) != default]


def refuse_unhonoured_flags(args: argparse.Namespace) -> None:
    """A UserError naming the predict flags a video run would ignore (3D lifting, overlays, batches)."""
    flags = _unhonoured_flags(args)
    if flags:
        raise UserError(f"a video is predicted frame by frame into JSON lines (and --video-output); it cannot "
                        f"honour {', '.join(flags)}: leave {'it' if len(flags) == 1 else 'them'} out, or predict "
                        "the frames as image files")


def refuse_video_flags(args: argparse.Namespace) -> None:
    """A UserError naming the video flags given to a run on image files (they would be ignored)."""
    flags = [flag for dest, flag in (("video_output", "--video-output"), ("jsonl", "--jsonl"),
                                     ("max_frames", "--max-frames")) if getattr(args, dest, None) is not None]
    if flags:
        raise UserError(f"{', '.join(flags)} {'is' if len(flags) == 1 else 'are'} for a video or --camera; the "
                        "paths name images: leave them out, or name one video")


def is_video_request(args: argparse.Namespace) -> bool:
    """Whether the command names a camera or a video file."""
    from pifhands.video.frames import VIDEO_SUFFIXES

    return args.camera is not None or any(Path(p).suffix.lower() in VIDEO_SUFFIXES for p in args.paths)


def run_video(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from pifhands.cli.common import predictor_from_args
    from pifhands.network.checkpoint import resolve_device
    from pifhands.video.frames import VIDEO_SUFFIXES, FrameSource, VideoSink
    from pifhands.video.run import predict_video

    if args.camera is not None and args.paths:
        raise UserError("give either --camera or paths, not both")
    if args.camera is None and (len(args.paths) != 1 or Path(args.paths[0]).suffix.lower() not in VIDEO_SUFFIXES):
        raise UserError("give one video at a time (images and videos are predicted by separate runs)")
    refuse_unhonoured_flags(args)
    device = resolve_device(args.device)
    source = FrameSource(args.camera if args.camera is not None else args.paths[0], args.max_frames)
    name = f"camera{args.camera}" if args.camera is not None else Path(args.paths[0]).stem
    json_dir = Path(args.json_output)
    if args.jsonl:
        jsonl = Path(args.jsonl)
        if not jsonl.parent.exists():
            raise UserError(f"the folder of --jsonl {jsonl} does not exist")
    else:
        if json_dir.exists() and not json_dir.is_dir():
            raise UserError(f"-o/--json-output {json_dir} is a file, not a folder")
        json_dir.mkdir(parents=True, exist_ok=True)
        jsonl = json_dir / f"{name}.jsonl"
    claim_outputs([("--jsonl" if args.jsonl else "-o", jsonl), ("--video-output", args.video_output)],
                  inputs=[*(("video", p) for p in args.paths), *command_inputs(args)])
    predictor = predictor_from_args(args, str(device), 1)
    sink = None
    first = None
    frames = iter(source)
    if args.video_output:
        first = next(frames, None)
        if first is not None:
            h, w = first.rgb.shape[:2]
            sink = VideoSink(args.video_output, source.fps, (w, h))

    def stream():
        if first is not None:
            yield first
        yield from frames

    bar = tqdm(total=source.frame_count or None, desc="predict", unit="frame", disable=args.no_progress,
               dynamic_ncols=True)
    try:
        summary = predict_video(predictor, stream(), jsonl, sink,
                                on_frame=lambda s: (bar.update(1), bar.set_postfix(fps=f"{s.fps:.1f}", refresh=False)))
    except KeyboardInterrupt:
        print("interrupted: the JSON lines written so far are whole", file=sys.stderr)
        raise
    finally:
        bar.close()
        if sink is not None:
            sink.close()
    rows = [("frames", summary.frames), ("frames per second", summary.fps), ("instances found", summary.instances),
            ("tracks (instances)", summary.tracks)]
    if summary.hand_tracks:
        rows.append(("tracks (hands)", summary.hand_tracks))
    rows.append(("JSON lines", str(jsonl)))
    if sink is not None:
        rows.append(("annotated video", str(sink.path)))
    if summary.failed_frames:
        rows.append(("frames that failed", summary.failed_frames))
    print_table(rows, title=f"predict: {name}, {summary.frames} frames")
    return 1 if summary.failed_frames else 0
