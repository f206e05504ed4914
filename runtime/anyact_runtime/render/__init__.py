"""Rendering: video writers, the cue overlay and the motion previews."""
