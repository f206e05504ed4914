"""``python -m anyact_runtime.server [flags]``: the same as ``anyact serve``."""
import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())
