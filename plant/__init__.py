"""plant package: the ACL-AMT driveline model (no CAN dependency) and its restbus.

``plant.params`` (vehicle files), ``plant.model`` (``Plant``), ``plant.analysis`` (the
paper's closed forms). See docs/plant.md.
"""
from . import analysis, model, params  # noqa: F401  (plant.params.load_vehicle etc.)
