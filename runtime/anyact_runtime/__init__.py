"""AnyAct runtime: numpy + onnxruntime + opencv only (never torch)."""
from .errors import AnyActError, BvhError
from .motion.motion import Motion


def generate(text=None, seconds=None, seed=0, **options) -> Motion:
    """Text -> Motion on the canonical skeleton at 20 fps (see anyact_runtime.generation.generator.generate)."""
    from .generation.generator import generate as _generate
    return _generate(text=text, seconds=seconds, seed=seed, **options)


__all__ = ["AnyActError", "BvhError", "Motion", "generate"]
__version__ = "0.1.0"
