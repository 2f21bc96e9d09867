"""``python -m hil.vm ...``: the same as ``python -m hil vm-run ...``."""
import sys

from .cli import main

sys.exit(main(prog="python -m hil.vm"))
