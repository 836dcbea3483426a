"""The decoder's settings (`DecoderConfig`) and the fixed constants of its rules."""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

#: the score of an instance with fewer confident joints is scaled by n / FIT_MIN_JOINTS
FIT_MIN_JOINTS = 4
#: fragments join across at most this many bones of joints missing from both
MERGE_MAX_HOPS = 5


@dataclass(frozen=True)
class DecoderConfig:
    """Decoder knobs; see `pifhands.decoder.greedy` (the steps) and the README for what each one does."""

    seed_threshold: float = 0.2
    instance_threshold: float = 0.15
    keypoint_threshold: float = 0.15
    cif_threshold: float = 0.1
    caf_threshold: float = 0.1
    hr_upsample: int = 1
    vote_norm: float = 6.0
    min_sigma: float = 1.0
    occupancy_min_radius: float = 4.0
    reverse_match: bool = True
    refine_with_cif: bool = True
    nms: bool = True
    force_complete: bool = False
    max_instances: int = 100
    merge_fragments: bool = True
    merge_slack: float = 1.5

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def updated(self, **changes: Any) -> "DecoderConfig":
        """A copy with the given settings changed; None values leave a setting as it is."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})
