"""Geometry: the one pinhole camera model and look-at (``camera``), the projection of cues with random
cameras and augmentation (``projection``), the JD view set and the metrics computed through it."""
