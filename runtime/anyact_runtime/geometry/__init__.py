"""Geometry: the one pinhole camera model and projection (with the augmented cue projection), the JD view
set and the metrics computed through it."""
