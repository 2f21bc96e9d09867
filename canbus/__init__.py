"""CAN plumbing above the contract (:mod:`dbc`): opening a python-can bus by
configuration (:mod:`canbus.bus`), the loopback hub (:mod:`canbus.hub`), bus logs
(:mod:`canbus.log`) and the one-line command-line helpers every entry point uses
(:mod:`canbus.cli`). Imports nothing of the plant, the TCU or the bench."""
