"""The learned 2D -> 3D hand lifter: a residual graph network over the keypoint model's bones (and an MLP control),
trained on synthetic hands; readers of two 3D hand datasets' formats for checking it.

    >>> from pifhands.lifter.checkpoint import load_lifter, lift_hands          # doctest: +SKIP
    >>> bundle = load_lifter("lifter.pt")                                       # doctest: +SKIP
    >>> xyz = lift_hands(bundle, uv, present, side)   # (N, 21, 3) palm-centred mm  # doctest: +SKIP

Modules: `graph` (adjacency from bones), `network` (GraphLifter, MLPLifter), `features` (input
normalisation, targets), `synth` (random 3D hands and cameras), `train` (the budgeted
trainer), `checkpoint` (the self-describing file, `lift_hands`), `results` (`keypoints_3d` in
prediction records), `fixtures3d` (RHD and InterHand2.6M 3D readers).
"""
