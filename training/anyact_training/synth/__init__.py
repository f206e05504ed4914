"""Synthetic data: procedural human motion, keypoint-image renders for the heads, the demo clip."""
