"""Entry point of ``python -m host_design``."""

import sys

from host_design.cli import main

if __name__ == "__main__":
    sys.exit(main())
