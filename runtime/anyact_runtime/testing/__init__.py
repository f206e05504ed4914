"""Test clips: synthetic renders of a figure with known 2D joints, and the hard tracking cases built on them."""
