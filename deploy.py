"""Deployment check: the exported policy alone on C MuJoCo, ``python deploy.py policy=<policy.pt>``
(see wbpose.deploy)."""

import sys

from wbpose.cli import run
from wbpose.deploy import main

if __name__ == "__main__":
    sys.exit(run(main))
