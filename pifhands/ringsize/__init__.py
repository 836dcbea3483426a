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
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "Combined": "pifhands.ringsize.combine",
    "combine_widths": "pifhands.ringsize.combine",
    "density_mode": "pifhands.ringsize.combine",
    "median_estimate": "pifhands.ringsize.combine",
    "thesis_estimate": "pifhands.ringsize.combine",
    "RingSizeConfig": "pifhands.ringsize.config",
    "FrameResult": "pifhands.ringsize.measure",
    "RingSizeResult": "pifhands.ringsize.measure",
    "combine_frames": "pifhands.ringsize.measure",
    "measure_frame": "pifhands.ringsize.measure",
    "ring_size": "pifhands.ringsize.measure",
    "ISO_8653": "pifhands.ringsize.sizes",
    "UK": "pifhands.ringsize.sizes",
    "US": "pifhands.ringsize.sizes",
    "size_for": "pifhands.ringsize.sizes",
    "sizes_for": "pifhands.ringsize.sizes",
    "thesis_size": "pifhands.ringsize.sizes",
    "FAILURES": "pifhands.ringsize.width",
    "FrameWidth": "pifhands.ringsize.width",
    "measure_width": "pifhands.ringsize.width",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
