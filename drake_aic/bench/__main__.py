"""``python -m drake_aic.bench [options]`` is ``drake-aic bench [options]``."""

import sys

from drake_aic.cli import main

sys.exit(main(["bench", *sys.argv[1:]]))
