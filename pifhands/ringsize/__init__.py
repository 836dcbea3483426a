"""Ring-finger width and ring size from RGB-D frames (the thesis's sections 4.5-4.6; docs/ring_size.md).

    >>> from pifhands.ringsize import sizes_for
    >>> s = sizes_for(18.0)
    >>> s["iso_8653"], s["us"], s["uk"], s["thesis_diameter_mm"]
    ('57', '8', 'O 1/2', 20)

One frame's width and many frames' ring size::

    from pifhands.ringsize import ring_size, measure_frame
    result = ring_size([(name, depth_mm, entries), ...], intrinsics, hand="right")
    result.to_dict()["width_mm"], result.to_dict()["iso_8653"]

Modules: `config` (RingSizeConfig, every parameter), `cloud` (depth map to point cloud), `width` (one
frame's measurement and its failure reasons), `combine` (the thesis's density mode; median with a
bootstrap interval), `sizes` (ISO 8653, US and UK tables as data; the thesis's rounding rule),
`measure` (frames and keypoint entries in, the result out), `synth` (the synthetic RGB-D hand of
known finger widths).
"""
from pifhands.ringsize.combine import Combined, combine_widths, density_mode, median_estimate, thesis_estimate
from pifhands.ringsize.config import RingSizeConfig
from pifhands.ringsize.measure import FrameResult, RingSizeResult, combine_frames, measure_frame, ring_size
from pifhands.ringsize.sizes import ISO_8653, UK, US, size_for, sizes_for, thesis_size
from pifhands.ringsize.width import FAILURES, FrameWidth, measure_width

__all__ = ["Combined", "combine_widths", "density_mode", "median_estimate", "thesis_estimate", "RingSizeConfig",
           "FrameResult", "RingSizeResult", "combine_frames", "measure_frame", "ring_size", "ISO_8653", "UK", "US",
           "size_for", "sizes_for", "thesis_size", "FAILURES", "FrameWidth", "measure_width"]
