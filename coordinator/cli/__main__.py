"""``python -m coordinator.cli``: the same as ``coopsearch``."""

import sys

from .app import main

sys.exit(main())
