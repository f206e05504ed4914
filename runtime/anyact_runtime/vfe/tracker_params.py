"""The settings of path A's tracker (:func:`~anyact_runtime.vfe.tracking.track_keypoints`)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TrackerParams"]


@dataclass(frozen=True)
class TrackerParams:
    """Settings of :func:`~anyact_runtime.vfe.tracking.track_keypoints`; distances in pixels at tracking resolution."""

    win_size: int = 21            # LK window of the plain hypothesis
    max_level: int = 3            # its pyramid levels: 0..max_level
    pred_win: int = 15            # LK window of the predicted (constant velocity) hypothesis
    pred_level: int = 0           # its pyramid levels: 0..pred_level
    fb_threshold: float = 1.0     # forward-backward error above which a point is lost
    min_eig_threshold: float = 1e-3   # LK's texture test (status 0 below)
    max_iterations: int = 30
    epsilon: float = 0.01
    border: float = 2.0           # a point closer than this to the image edge is lost
    max_short_side: int | None = 480  # downscale frames whose shorter side is larger (None: never)
    ncc_patch: int = 15           # side of the appearance patch (odd)
    ncc_search: int = 2           # the appearance test searches shifts of up to this many px
    ncc_threshold: float | None = 0.5   # lost below this best NCC with the keyframe (None: no test)
    ncc_drop: float | None = 0.2  # lost if NCC falls this far below its running average in one step
    disagreement: float = 8.0     # forward/backward tracks farther apart: one of them alone ...
    agreement_switch: bool = True  # ... forward before the frame where they agree best, backward after (False: halfway)
    drift_correction: bool = True  # ... unless they agree once each one's linear drift is taken out (within its patch radius)
    buffer_mb: float = 256.0      # RAM for the backward pass' frames; beyond it a temp file
    # ---- the patch tracker (method "patch"); "point" is the single-pixel tracker of issue 5 ----
    method: str = "patch"         # "patch" (median flow, dense fallback, re-acquisition) or "point"
    patch_grid: int = 5           # features per point: a patch_grid x patch_grid grid, re-seeded every step
    patch_radius: float | None = None   # half side of the grid (None: from the keyframe, per joint)
    pred_min: float = 0.25        # the predicted hypothesis runs when some point moves faster (px per step)
    patch_win: int = 21           # LK window of the grid features (plain hypothesis; levels 0..max_level)
    patch_iterations: int = 30    # LK iterations of the grid features (15 with window 15: faster, less accurate)
    feature_fb: float = 2.0       # a feature whose forward-backward error is larger is dropped
    min_good: int = 4             # fewer good features: the patch has no evidence (then dense flow)
    dense_fallback: bool = True   # DIS dense flow where the patch has too little texture
    dense_fb: float = 2.0         # its forward-backward error limit
    max_speed: float = 0.25       # motion model: at most this share of the short side per frame
    gate_factor: float = 3.0      # ... and at most gate_factor * radius off the constant-velocity prediction
    patch_ncc: float = 0.3        # masked below this appearance score (keyframe or recent template) ...
    patch_drop: float | None = 0.3  # ... or this far below its running average (a point being covered)
    patience: int = 2             # lost after more than this many weak frames in a row
    refresh: int = 2              # the recent template is refreshed every `refresh` confident steps ...
    refresh_min: float = 0.5      # ... where the keyframe template still matches this well (no drift)
    offset_age: float = 10.0      # a lost or weak joint is placed by its offsets to the others seen at most this many frames ago
    reacquire: float | None = 0.8  # a lost point is re-acquired where the keyframe patch matches this well
    reacquire_radius: float = 0.12  # ... searched within this share of the short side of its coasting position
    min_confidence: float = 0.1   # joints below this confidence are masked
    gap_fill_seconds: float | None = 1.0  # lost between two of its keyframes at most this far apart: interpolated (None: never)
    root_fallback: bool = True    # estimate a lost root from the other joints' tracks
    coherence_gate: float | None = 2.0  # joints outside the best group fitting in this x the clicked extent: masked (None: off)

    def __post_init__(self) -> None:
        for name in ("win_size", "pred_win", "ncc_patch", "patch_win"):
            v = getattr(self, name)
            if v < 5 or v % 2 == 0:
                raise ValueError(f"{name} must be an odd int >= 5, got {v}")
        if not (0 <= self.pred_level <= self.max_level <= 8):
            raise ValueError(f"need 0 <= pred_level <= max_level <= 8, got {self.pred_level}, {self.max_level}")
        if self.max_short_side is not None and self.max_short_side < 32:
            raise ValueError(f"max_short_side must be >= 32 or None, got {self.max_short_side}")
        if self.gap_fill_seconds is not None and not self.gap_fill_seconds >= 0:
            raise ValueError(f"gap_fill_seconds must be >= 0 or None, got {self.gap_fill_seconds}")
        if self.coherence_gate is not None and not self.coherence_gate > 0:
            raise ValueError(f"coherence_gate must be > 0 or None, got {self.coherence_gate}")
        if self.method not in ("patch", "point"):
            raise ValueError(f"method must be 'patch' or 'point', got {self.method!r}")
        if self.patch_grid < 2 or self.min_good < 1:
            raise ValueError("patch_grid must be >= 2 and min_good >= 1")
        if not (self.fb_threshold > 0 and self.border >= 0 and self.disagreement > 0
                and self.buffer_mb >= 0 and self.ncc_search >= 0):
            raise ValueError("fb_threshold and disagreement must be > 0; border, buffer_mb, ncc_search >= 0")

