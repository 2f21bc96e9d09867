"""The TCU as an ECU on the bus: UDS (ISO 14229-1) over ISO-TP (ISO 15765-2), a fault
memory with ISO 14229 status bytes in the NVM file. docs/diag.md describes it.

    transport.py  can-isotp fed by the node's loop, its timers on the node's clock
    server.py     the UDS services (request bytes in, response bytes out)
    security.py   SecurityAccess seed/key, attempt counter, delay
    dtc.py        the DTC table and the fault memory (debounce, confirmation, aging, snapshot)
    dids.py       the data identifiers (shared with the tester, tools/diag.py)
    ecu.py        DiagEcu: the four together, what tcu.node calls each cycle

Nothing here is imported by tcu.core; the controller never sees the diagnostic server.
"""
