"""Error types. Every bad input raises one of these with a message naming what is wrong."""


class AnyActError(ValueError):
    """Base class of the project's input errors."""


class BvhError(AnyActError):
    """A BVH file that cannot be read or does not fit the canonical skeleton."""
