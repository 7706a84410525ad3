"""``python -m coordinator.cli``: the same as ``coopsearch``."""

import sys

from .app import main

# Guarded: a spawned child (the recorder) imports this module again as __mp_main__.
if __name__ == "__main__":
    sys.exit(main())
