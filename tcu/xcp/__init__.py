"""XCP on CAN measurement and calibration slave of the TCU (docs/xcp.md).

    image.py    the calibration as a byte-addressable image (working page over a reference page)
    measure.py  the TCU's measurable state (inputs, outputs, controller state) as bytes
    slave.py    the protocol: commands, seed & key, calibration pages, dynamic DAQ
    attach.py   the slave on a node's bus: commands answered as they come, DAQ after the cycle
    a2l.py      the A2L file from the calibration schema and the measurable state
    seedkey.py  the bench's seed & key algorithm (shared with the master)

``tcu.core`` imports none of this; the slave never runs inside a controller step.
"""
