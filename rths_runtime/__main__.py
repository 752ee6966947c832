"""``python -m rths_runtime``: the runtime's command line (:mod:`rths_runtime.cli`)."""

import sys

from rths_runtime.cli import main

__all__ = ["main"]

if __name__ == "__main__":
    sys.exit(main())
