"""AnyAct runtime: numpy + onnxruntime + opencv only (never torch)."""
from .errors import AnyActError, BvhError
from .motion import Motion

__all__ = ["AnyActError", "BvhError", "Motion"]
__version__ = "0.1.0"
