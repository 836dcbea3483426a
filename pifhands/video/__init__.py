"""Video: frames from files or cameras through the predictor, identities kept by a tracker.

    >>> from pifhands.video.run import predict_video                          # doctest: +SKIP
    >>> summary = predict_video(predictor, open_frames("clip.mp4"), "clip.jsonl")   # doctest: +SKIP

Modules: `frames` (reading frames with OpenCV: files and camera indices; the annotated video
writer), `tracking` (greedy OKS matching with a short memory, for instances and hands),
`run` (the loop: predict, track, one JSON line per frame, the annotated video, frames per second).
"""
