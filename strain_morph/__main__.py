"""``python -m strain_morph SOURCE TARGET --frames N --out PATH``: see ``strain_morph.cli``."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
