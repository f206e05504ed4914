"""Data: the mocap readers and the retarget onto the canonical skeleton, the data build (`make data`), captions,
the augmentations, the tokens and the condition caches the adapter stages read."""
