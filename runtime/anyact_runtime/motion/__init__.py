"""The motion core: the canonical skeleton, rotations, the Motion type, its BVH files, features and edits."""
