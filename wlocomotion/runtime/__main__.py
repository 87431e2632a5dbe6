"""``python -m wlocomotion.runtime``: see :mod:`wlocomotion.runtime.cli` (exit statuses there)."""

import sys

from .cli import run_cli

if __name__ == "__main__":
    sys.exit(run_cli())
