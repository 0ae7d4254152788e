"""Training: ``python train.py task=<name> [key=value ...]`` (see wbpose.apps.train)."""

import sys

from wbpose.apps.train import main
from wbpose.cli import run

if __name__ == "__main__":
    sys.exit(run(main))
