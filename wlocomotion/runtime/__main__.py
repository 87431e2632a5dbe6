"""``python -m wlocomotion.runtime``: see :mod:`wlocomotion.runtime.cli`."""

import sys

from .cli import main

if __name__ == "__main__":
    try:
        main()
    except ValueError as err:  # a refused bundle, bad limits or calibration: say why, no traceback
        sys.exit(f"error: {err}")
