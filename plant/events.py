"""Discrete events of the plant (lock-ups, break-aways, engagements, ...)."""
from collections import namedtuple

Event = namedtuple("Event", "t kind where value")
Event.__doc__ = ("A discrete event: t [s]; kind in {lock_up, break_away, clash, stall, engage, "
                 "disengage, blocker, interlock, rev_limit, unlock_tieup}; where = element "
                 "('CL', 'ACL', 'rail12', 'rail34', 'engine'); value = a number (gear, slip rpm, ...)")
