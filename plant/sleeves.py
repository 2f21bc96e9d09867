"""Shift rails, sleeves and blocking synchronisers (paper eq. 9 to 11, Fig. 3).

Two rails: rail 0 carries gears 1 (sleeve at -x_engaged) and 2 (+x_engaged), rail 1
gears 3 and 4. A sleeve moves at ``min(v_max, v_per_N F_shift)`` towards its target; at
the blocker ring (``x_blocker``) it is held while the cone speed difference is outside
``sync_tol`` and the cone's friction acts (that torque and the cone's stick test are
the driveline's, plant.model / plant.friction); a synchroniser that cannot block
(worn) lets the sleeve reach the teeth unsynchronised: a ``clash`` event, no
engagement. Pulling out of a loaded gear, the dog teeth resist with
``dog_mu |T_gi tau_i| / dog_radius`` (eq. 9, case 2). An interlock holds one rail in
neutral while the other is out.

:meth:`Rails.move` moves one rail by one step and reports what the driveline must do
(engage or disengage a gear); the plant does the momentum-conserving merge.
"""
from __future__ import annotations

from .events import Event

from dbc.protocol import RAD_S_PER_RPM as RAD_S, RPM_PER_RAD_S as RPM

NOTHING, DISENGAGED, ENGAGE = 0, 1, 2
RAIL_NAMES = ("rail12", "rail34")


class Rails:
    """The two rails' state: sleeve positions ``x`` [m], the gear each rail's sleeve
    is held at the blocker for (``blk``, 0 none), the cone speed difference when it got
    there (``d_prev``), and whether a clash / interlock event may be reported again."""

    __slots__ = ("x", "blk", "d_prev", "armed", "x_blk", "x_eng", "x_il", "v_perN", "v_max",
                 "sync_tol", "dog_k", "tau", "dt", "jg")

    def __init__(self, sy, tau, dt: float):
        """``sy``: the vehicle file's synchroniser section; ``tau``: gear ratios."""
        self.x_blk = sy.x_blocker_mm * 1e-3
        self.x_eng = sy.x_engaged_mm * 1e-3
        self.x_il = sy.x_interlock_mm * 1e-3
        self.v_perN = sy.v_per_N
        self.v_max = sy.v_max
        self.sync_tol = sy.sync_tol_rpm * RAD_S
        self.dog_k = sy.dog_mu / sy.dog_radius_m                 # N per Nm of tooth torque
        self.tau = tuple(tau)
        self.dt = dt
        self.x = [0.0, 0.0]
        self.blk = [0, 0]
        self.d_prev = [0.0, 0.0]
        self.armed = [True, True]
        self.jg = 0

    def target(self, command: int) -> float:
        """Sleeve position for a rail command (0 neutral, 1 low gear, 2 high gear)."""
        return 0.0 if command == 0 else (-self.x_eng if command == 1 else self.x_eng)

    def speed(self, F: float) -> float:
        """Free sleeve speed under the shift force F [N]."""
        return min(self.v_max, self.v_perN * F)

    def idle(self, x_tgt) -> bool:
        x, blk = self.x, self.blk
        return (x[0] == x_tgt[0] and not blk[0]) and (x[1] == x_tgt[1] and not blk[1])

    def move(self, r, xt, g, acl_lk, T_tooth, wp, ws, F, v_sl, holds, events, t) -> int:
        """Move rail r one step towards xt. g: the engaged gear (0 none); acl_lk: the
        ACL locked (5th); T_tooth: the torque on the engaged gear's teeth |T_gi tau_i|;
        wp, ws: primary and secondary speeds; holds: this synchroniser can block.
        Returns NOTHING, DISENGAGED (the rail's gear came out) or ENGAGE (the sleeve
        went through with matched speeds; the gear is ``self.jg``)."""
        dt = self.dt
        xr, blk, armed = self.x, self.blk, self.armed
        x_blk, x_il = self.x_blk, self.x_il
        x = xr[r]
        lo, hi = (1, 2) if r == 0 else (3, 4)
        rail_gear = g if g in (lo, hi) else 0
        action = NOTHING
        if rail_gear:
            xs_ = 1.0 if x > 0.0 else -1.0
            if xt * xs_ > 0.0 and abs(xt) >= abs(x):
                x = x + xs_ * v_sl * dt
                if abs(x) > abs(xt):
                    x = xt
            else:
                # pulling out of gear: the loaded dog teeth resist (eq. 9, case 2)
                F_res = self.dog_k * T_tooth
                if F > F_res:
                    v = min(self.v_max, self.v_perN * (F - F_res))
                    x -= xs_ * v * dt
                    if abs(x) < x_blk:
                        action = DISENGAGED
                        events.append(Event(t, "disengage", RAIL_NAMES[r], rail_gear))
                        armed[r] = True
        elif blk[r]:
            side = 1.0 if x > 0.0 else -1.0
            if xt * side <= 0.0:
                blk[r] = 0                          # target changed: back off
                x -= side * v_sl * dt
        else:
            step = v_sl * dt
            x_new = x + step if xt > x else x - step
            if (xt - x) * (xt - x_new) <= 0.0:
                x_new = xt
            other = xr[1 - r]
            if abs(x_new) > x_il and abs(x_new) > abs(x) and abs(other) > x_il:
                x_new = x_il if x_new > 0.0 else -x_il     # interlock
                if abs(x) <= x_il and armed[r]:
                    events.append(Event(t, "interlock", RAIL_NAMES[r], other))
                    armed[r] = False
            if abs(x) < x_blk <= abs(x_new):
                jg = hi if x_new > 0.0 else lo
                tj = self.tau[jg - 1]
                d = wp / tj - ws
                other_ok = not g if (g or acl_lk) else True
                if -self.sync_tol < d < self.sync_tol and other_ok:
                    self.jg = jg
                    action = ENGAGE
                else:
                    x_new = x_blk if x_new > 0.0 else -x_blk
                    blk[r] = jg
                    self.d_prev[r] = d
                    if not holds:
                        if armed[r]:
                            events.append(Event(t, "clash", RAIL_NAMES[r], d * RPM))
                            armed[r] = False
                    else:
                        events.append(Event(t, "blocker", RAIL_NAMES[r], d * RPM))
            if abs(x_new) < x_il:
                armed[r] = True
            x = x_new
        xr[r] = x
        return action

