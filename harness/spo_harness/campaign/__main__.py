"""Entry point of ``python -m spo_harness.campaign``."""

import sys

from spo_harness.campaign.cli import main

if __name__ == "__main__":
    sys.exit(main())
