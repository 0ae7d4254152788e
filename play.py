"""Headless rollouts: ``python play.py [key=value ...]`` (see wbpose.apps.play)."""

import sys

from wbpose.apps.play import main
from wbpose.cli import run

if __name__ == "__main__":
    sys.exit(run(main))
