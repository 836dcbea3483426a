"""Depth lifting: 2D keypoints plus a depth map and camera intrinsics to 3D joints in the camera frame.

    >>> import numpy as np
    >>> from pifhands.depth.camera import Intrinsics, back_project, project
    >>> intr = Intrinsics(fx=500.0, fy=500.0, cx=320.0, cy=240.0)
    >>> back_project(project(np.array([[10.0, -5.0, 400.0]]), intr), np.array([400.0]), intr).round(6).tolist()
    [[10.0, -5.0, 400.0]]

Lifting a prediction's annotations with a depth map (docs/3d.md)::

    from pifhands.depth.results import lift_annotations
    lifted = lift_annotations(annotations, depth_mm, intr)   # extra["keypoints_3d"], ["keypoints_3d_status"]

Modules: `camera` (Intrinsics, reading, project / back_project / undistort_points), `depth_io`
(16-bit PNG depth maps in mm), `config` (LiftConfig), `lifting` (the per-keypoint read, k = 3 fill,
surface correction, skeleton check and statuses, on arrays), `results` (predictions files, records
and Annotations).
"""
