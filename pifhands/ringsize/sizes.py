"""Ring sizes as data, and the finger width to a size.

A finger of width d (its diameter at the ring's place, mm) wants a ring of inner diameter d, inner
circumference pi d. Tables (label, inner circumference mm):

- `ISO_8653`: ISO 8653:2016 (Jewellery -- Ring-sizes -- Definition, measurement and designation): the
  size is the ring's inner circumference in mm; its ring stick runs from size 41 to 76.
- `US`: the United States and Canada scale (whole and half sizes 0 to 16): size 0 is an inner diameter
  of 0.458 in (11.63 mm) and each whole size adds 0.032 in (0.8128 mm) of diameter (the conversion
  chart of the Wikipedia article "Ring size"; quarter sizes exist too and are not listed here).
- `UK`: the alphabetical scale of the United Kingdom, Ireland, Australia and New Zealand (British
  Standard BS 6820:1987), A to Z with half sizes: on the same chart each letter is one US size apart
  in diameter and letter A sits at US size 1/2 (12.04 mm), so a half letter is a quarter US size
  (0.2032 mm of diameter).

`size_for` picks the table's size nearest to the finger's circumference ('nearest') or the smallest
one not below it ('up'). `thesis_size` is the thesis's rounding rule (section 4.6), on the width in mm.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

INCH_MM = 25.4
US_SIZE0_DIAMETER_MM = 0.458 * INCH_MM
US_STEP_DIAMETER_MM = 0.032 * INCH_MM


def _label(value: float) -> str:
    whole, half = int(value), value - int(value) > 0
    return f"{whole}{' 1/2' if half else ''}" if whole or not half else "1/2"


ISO_8653: tuple[tuple[str, float], ...] = tuple((str(c), float(c)) for c in range(41, 77))
US: tuple[tuple[str, float], ...] = tuple(
    (_label(float(s)), float(math.pi * (US_SIZE0_DIAMETER_MM + US_STEP_DIAMETER_MM * s)))
    for s in np.arange(0.0, 16.01, 0.5))
UK: tuple[tuple[str, float], ...] = tuple(
    (f"{chr(ord('A') + k // 2)}{' 1/2' if k % 2 else ''}",
     math.pi * (US_SIZE0_DIAMETER_MM + US_STEP_DIAMETER_MM * (0.5 + 0.25 * k))) for k in range(51))
TABLES = {"iso": ISO_8653, "us": US, "uk": UK}


def size_for(width_mm: float, table: tuple[tuple[str, float], ...], rule: str = "nearest") -> str | None:
    """The size label for a finger of this width (None: beyond the table, or no width)."""
    if not np.isfinite(width_mm):
        return None
    circ = math.pi * width_mm
    values = np.array([c for _, c in table])
    step = float(np.diff(values).mean())
    if circ < values[0] - step / 2 or circ > values[-1] + (step / 2 if rule == "nearest" else 0.0):
        return None
    if rule == "nearest":
        return table[int(np.argmin(np.abs(values - circ)))][0]
    if rule == "up":
        return table[int(np.searchsorted(values, circ - 1e-9))][0]
    raise ValueError(f"unknown size rule {rule!r} (nearest, up)")


def thesis_size(width_mm: float) -> int | None:
    """The thesis's rule: with w the final width, the size is trunc(w) + 1 where w - trunc(w) > 0.65,
    else trunc(w) + 2 (an inner diameter in whole mm; None without a width)."""
    if not np.isfinite(width_mm):
        return None
    whole = math.trunc(width_mm)
    return whole + 1 if width_mm - whole > 0.65 else whole + 2


def sizes_for(width_mm: float, rule: str = "nearest") -> dict[str, Any]:
    """Inner diameter and circumference, the ISO, US and UK sizes and the thesis's size of a width."""
    thesis = thesis_size(width_mm)
    ok = np.isfinite(width_mm)
    return {"inner_diameter_mm": round(float(width_mm), 3) if ok else None,
            "inner_circumference_mm": round(math.pi * float(width_mm), 3) if ok else None,
            "iso_8653": size_for(width_mm, ISO_8653, rule), "us": size_for(width_mm, US, rule),
            "uk": size_for(width_mm, UK, rule), "thesis_diameter_mm": thesis,
            "thesis_iso_8653": size_for(float(thesis), ISO_8653, rule) if thesis is not None else None}
