"""``python -m pz_dataset``: the ``pz`` command."""

import sys

from pz_dataset.cli import main

if __name__ == "__main__":
    sys.exit(main())
