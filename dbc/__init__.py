"""The CAN contract between the TCU and the plant: the DBC file and where to find it."""
from pathlib import Path

DBC_PATH = Path(__file__).with_name("aclamt.dbc")
