"""A scripted 60 s drive for exercising the plant without the TCU.

Not a controller: a fixed open-loop sequence with the bare minimum of feedback (a
clutch-slip launch, ACL upshifts 1->2->3->4 in the paper's manner: ACL handover, sleeve
to neutral, engine + ACL synchronisation with eq. 26's proportional term, the
synchroniser finishing, ACL release; then cruise, coast, brake to standstill). It
drives every branch of the model: slip and lock of both clutches, blocker and
engagement, interventions on both paths, idle control, wheel stick at standstill.
Used by tools/bench_plant.py and the energy-closure test.
"""
from __future__ import annotations

from .model import PATH_FAST, RAD_S, TQ_EXACT, TQ_NONE, Plant

from dbc.protocol import CYCLE_S as TICK  # command update period [s] (the TCU cycle)  # noqa: E402
SHIFT_RPM = 3500.0            # upshift threshold (paper section 6)


class ScriptedDrive:
    """Call ``run(plant, duration)``; the plant should start at standstill in 1st."""

    def __init__(self):
        self.phase = "IDLE"
        self.t_phase = 0.0
        self.next_gear = 0
        self.shifts = 0

    def _rail(self, p: Plant, gear: int, force: float):
        c = p.cmd
        if gear in (1, 2):
            c.sleeve_target_12 = gear
            c.sleeve_target_34 = 0
        elif gear in (3, 4):
            c.sleeve_target_34 = gear - 2
            c.sleeve_target_12 = 0
        else:
            c.sleeve_target_12 = c.sleeve_target_34 = 0
        c.F_shift = force

    def tick(self, p: Plant) -> None:
        c, d, t = p.cmd, p.driver, p.t
        self.t_phase += TICK
        ph = self.phase
        if t < 1.0:
            d.pedal = 0.0
        elif t < 25.0:
            d.pedal = 0.6
        elif t < 40.0:
            d.pedal = 0.25
        else:
            d.pedal = 0.0
        d.brake_pressure = 30.0 if t >= 48.0 and p.v_veh > 0.0 else (5.0 if t >= 48.0 else 0.0)
        if ph == "IDLE":
            c.T_CL_req = 0.0
            if t >= 1.0:
                self._go("LAUNCH")
        elif ph == "LAUNCH":
            # hold the engine near 1800 rpm by the clutch capacity until it locks
            err = p.omega_e - 1800.0 * RAD_S
            c.T_CL_req = max(0.0, p.T_e + 2.0 * err)
            if p.cl_state == 2:
                c.T_CL_req = 380.0
                self._go("DRIVE")
        elif ph == "DRIVE":
            c.tq_req_type = TQ_NONE
            c.T_ACL_req = 0.0
            if (p.omega_e > SHIFT_RPM * RAD_S and p.gear_engaged in (1, 2, 3) and d.pedal > 0.0):
                self.next_gear = p.gear_engaged + 1
                self._go("HANDOVER")
            if t >= 48.0 and p.omega_e < 1100.0 * RAD_S:
                c.T_CL_req = 0.0
                self._rail(p, 0, 600.0)
                self._go("STOP")
        elif ph == "HANDOVER":
            # ACL takes over the engine torque (eq. 9, 2nd case) in 0.1 s
            c.T_ACL_req = min(1.0, self.t_phase / 0.1) * max(p.T_e_driver, 0.0)
            if self.t_phase >= 0.1:
                self._rail(p, 0, 800.0)
                self._go("DISENGAGE")
        elif ph == "DISENGAGE":
            if p.gear_engaged == 0:
                self._rail(p, self.next_gear, 300.0)
                self._go("SYNC")
        elif ph == "SYNC":
            # engine + ACL bring the primary to the next gear's speed (eq. 24-26, P only)
            T_acl = 150.0
            c.T_ACL_req = T_acl
            w_next = p.omega_s * p.vehicle.driveline.tau[self.next_gear - 1]
            c.tq_req_type, c.tq_req_path = TQ_EXACT, PATH_FAST
            c.tq_req_value = T_acl + 1.0 * (w_next - p.omega_p)
            if p.gear_engaged == self.next_gear:
                self._go("RELEASE")
        elif ph == "RELEASE":
            c.tq_req_type = TQ_NONE
            c.T_ACL_req = max(0.0, 150.0 * (1.0 - self.t_phase / 0.15))
            if self.t_phase >= 0.15:
                c.T_ACL_req = 0.0
                self.shifts += 1
                self._go("DRIVE")
        elif ph == "STOP":
            c.T_CL_req = 0.0

    def _go(self, phase: str) -> None:
        self.phase = phase
        self.t_phase = 0.0

    def run(self, p: Plant, duration: float) -> None:
        n = int(round(TICK / p.dt))
        for _ in range(int(round(duration / TICK))):
            self.tick(p)
            p.advance(n)
