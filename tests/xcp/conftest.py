"""tests/xcp: the TCU's XCP slave, its calibration image and its A2L (docs/xcp.md)."""
