"""The powertrain's roll on its mounts (docs/plant.md, "Engine mount: the powertrain's roll").

A transverse front-drive powertrain (engine, clutch, gearbox and final drive in one
block) hangs on elastic mounts. Every torque between its rotating parts (combustion,
clutches, gear meshes) is internal to the block; the one torque that leaves it is the
half-shafts', so the block reacts it on its mounts and rolls about an axis parallel to the
crankshaft and the half-shafts by an angle phi (positive in the wheels' forward
direction). One rotational DOF:

    J_b phi'' = -T_ds - T_m,     T_m = k_m phi + c_m phi'           (the body gets +T_m)

with T_ds the half-shaft torque (its reaction on the block), J_b the block's roll inertia
about that axis and k_m, c_m the mounts' roll stiffness and damping. The shafts' speeds
of the plant (omega_e, omega_p, omega_s) are relative to the block, as the gearbox's
ratios and the speed sensors (mounted on the block) see them; the half-shaft's inboard end
turns at omega_s / tau_f + phi' (absolute), so the mount is a spring in series with the
half-shaft: statically 1 / k = 1 / k_ds + 1 / k_m.

Left out (quantified by :func:`shuffle_modes`, ``coupling=True``): the inertia coupling
of the spinning parts with the block's roll, sum J_i n_i omega_i phi' in the kinetic
energy (n_i the ratio of shaft i to the wheels with its sign of rotation): on the
reference sedan it raises the shuffle frequency with the mount by 2 % (1st) to 7 % (4th),
taking back part of the mount's -14 %; the plant without it overstates the mount's effect. Sources: Jeong & Singh, "Analytical methods of decoupling the automotive engine torque
roll axis", J. Sound Vib. 234 (2000) 85-114 (the roll about the torque roll axis as the
powertrain's response to the drive torque); the survey of the field, Yu, Naganathan,
Dukkipati, "A literature review of automotive vehicle engine mounting systems", Mechanism
and Machine Theory 36 (2001) 123-142. The numbers of the shipped vehicles (assumed, within
the 8-15 Hz typical of the roll mode) are in docs/plant.md.

Integration (exact energy): over one step of dt the block's mean speed is affine in the
half-shaft torque T of that step, w_mid = b0 + b1 T (:meth:`Mount.series`; implicit
midpoint rule for the mount's spring and damper, as for the half-shaft), so the
half-shaft's own solve stays closed-form; :meth:`Mount.step` then advances the block with
the T found. The spring's work equals its potential energy change exactly, the damper's
is booked as a loss.
"""
from __future__ import annotations

import math


class Mount:
    """One rotational DOF of the powertrain block on its mounts (SI units).

    State ``phi`` [rad], ``w`` [rad/s]; ``T_m`` the mount torque on the body (spring and
    damper of the last step, at its mid-point), ``T_ds`` the half-shaft torque the block
    reacted in the last step; ``E_damp`` the damper's loss [J] since the start.
    """

    __slots__ = ("J", "k", "c", "phi", "w", "T_m", "T_ds", "E_damp", "_dt", "_h", "_D")

    def __init__(self, J: float, k: float, c: float):
        if not (J > 0.0 and k > 0.0 and c >= 0.0):
            raise ValueError("mount: need J > 0, k > 0, c >= 0")
        self.J, self.k, self.c = float(J), float(k), float(c)
        self.phi = self.w = 0.0
        self.T_m = self.T_ds = 0.0
        self.E_damp = 0.0
        self._dt = self._h = self._D = 0.0

    @classmethod
    def from_vehicle(cls, vehicle) -> "Mount | None":
        """The mount of a vehicle file's ``[mount]`` section; None when ``model = "rigid"``
        (the block fixed to the body), the half-shaft is rigid (no twist to be in
        series with) or the car is rear-driven (a longitudinal block reacts the
        propshaft's torque, k_m tau_f^2 at the wheels: left rigid, docs/plant.md). The file gives the roll inertia, the block's natural frequency on
        its mounts alone and the damping ratio: k = J (2 pi f)^2, c = 2 zeta sqrt(k J)."""
        m = vehicle.mount
        if m.model != "elastic" or not vehicle.driveline.compliance or vehicle.vehicle.drive != "front":
            return None
        k = m.J_kgm2 * (2.0 * math.pi * m.f_Hz) ** 2
        return cls(m.J_kgm2, k, 2.0 * m.zeta * math.sqrt(k * m.J_kgm2))

    @property
    def f_Hz(self) -> float:
        """Undamped natural frequency of the block on its mounts alone, sqrt(k / J) / 2 pi."""
        return math.sqrt(self.k / self.J) / (2.0 * math.pi)

    def energy(self) -> float:
        """Kinetic energy of the roll plus the mounts' potential energy [J]."""
        return 0.5 * self.J * self.w * self.w + 0.5 * self.k * self.phi * self.phi

    def kinetic(self) -> float:
        return 0.5 * self.J * self.w * self.w

    def potential(self) -> float:
        return 0.5 * self.k * self.phi * self.phi

    def series(self, dt: float) -> tuple[float, float]:
        """(b0, b1): the block's mean speed over the next step is b0 + b1 T for a
        half-shaft torque T in that step (implicit midpoint rule of the mount:
        T_m = k (phi + w_mid dt / 2) + c w_mid, w_mid = w + (-T - T_m) dt / (2 J))."""
        if dt != self._dt:                       # constants of the step size, once
            self._dt, self._h = dt, 0.5 * dt / self.J
            self._D = 1.0 + self._h * (0.5 * self.k * dt + self.c)
        h, D = self._h, self._D
        return (self.w - h * self.k * self.phi) / D, -h / D

    def step(self, T: float, dt: float) -> tuple[float, float]:
        """Advance one step with the half-shaft torque T on the block (as -T).
        Returns (w_mid, damper loss of the step [J]); w_mid is the mean speed the
        half-shaft's twist must use (the value :meth:`series` promised for this T)."""
        if dt != self._dt:
            self.series(dt)
        k, c, phi = self.k, self.c, self.phi
        wm = (self.w - self._h * (k * phi + T)) / self._D          # = b0 + b1 T of series()
        self.T_m = k * (phi + 0.5 * wm * dt) + c * wm
        self.phi = phi + wm * dt
        self.w = 2.0 * wm - self.w
        self.T_ds = T
        loss = c * wm * wm * dt
        self.E_damp += loss
        return wm, loss


# ---------------------------------------------------------------- linear analysis
def shuffle_modes(vehicle, gear: int, mount: Mount | None = None, coupling: bool = True,
                  v_mps: float | None = None, surface: str = "dry") -> list[tuple[float, float]]:
    """The driveline's oscillatory modes in ``gear`` (1..5: clutch locked, gear or ACL
    locked) linearised, as [(f_Hz, zeta), ...] from low to high frequency.

    Coordinates at the wheels: q the gearbox output relative to the block (the rotating
    parts, inertia J_1 = (J_e + J_p) (tau_i tau_f)^2 + J_s tau_f^2), phi the block (if
    ``mount``), the driven wheels and the vehicle body (m R^2 + the non-driven wheels).
    Half-shaft k_ds, c_ds between q + phi and the wheels. Tyres: ``v_mps`` None = rigid
    (wheels and body one inertia); else the plant's transient tyre linearised at speed v
    on ``surface`` (a Maxwell element: spring B C D F_z R^2 / sigma in series with a
    damper B C D F_z R^2 / v). ``coupling``: the spinning parts' kinetic energy with the
    block's roll, (J_e + J_p) (tau_i tau_f q' + phi')^2 + J_s (-tau_f q' + phi')^2 / 2
    (crank and primary turn with the wheels, the secondary shaft against them, as in a
    two-shaft transverse gearbox)."""
    import numpy as np                  # here: the plant's step does not need it (start-up time)

    from .tyres import SURFACES
    dl, vv = vehicle.driveline, vehicle.vehicle
    ti, tf, R = dl.tau[gear - 1], dl.tau_f, vv.wheel_radius_m
    Jep = dl.J_e + dl.J_p
    names = ["q"] + (["phi"] if mount else []) + (["w", "v"] if v_mps else ["w"])
    n = len(names)
    ix = {nm: i for i, nm in enumerate(names)}
    M = np.zeros((n, n))
    K = np.zeros((n, n))
    C = np.zeros((n, n))
    M[0, 0] = Jep * (ti * tf) ** 2 + dl.J_s * tf ** 2
    if mount:
        p = ix["phi"]
        M[p, p] = mount.J
        if coupling:
            cx = Jep * ti * tf - dl.J_s * tf
            M[0, p] = M[p, 0] = cx
        K[p, p] += mount.k
        C[p, p] += mount.c
    J_V = vv.mass_kg * R * R + 0.5 * vv.J_wheels
    M[ix["w"], ix["w"]] = 0.5 * vv.J_wheels if v_mps else J_V + 0.5 * vv.J_wheels
    if v_mps:
        M[ix["v"], ix["v"]] = J_V
    # half-shaft between (q + phi) and w
    a = np.zeros(n)
    a[0] = 1.0
    if mount:
        a[ix["phi"]] = 1.0
    a[ix["w"]] = -1.0
    K += dl.k_ds * np.outer(a, a)
    C += dl.c_ds * np.outer(a, a)
    # first-order form, with the tyre's force state when it has one
    m_ = n + n + (1 if v_mps else 0)
    A = np.zeros((m_, m_))
    Minv = np.linalg.inv(M)
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -Minv @ K
    A[n:2 * n, n:2 * n] = -Minv @ C
    if v_mps:
        B_, C_, D_, _E = SURFACES[surface]
        front = vv.drive == "front"
        psi = vv.front_axle_load_share if front else 1.0 - vv.front_axle_load_share
        Cx = B_ * C_ * D_ * vv.mass_kg * vv.g * psi          # slip stiffness [N per unit slip]
        sigma = vehicle.tyres.relaxation_length_m
        kt = Cx * R * R / sigma                                # [Nm/rad] at the wheels
        iT = 2 * n
        b = np.zeros(n)
        b[ix["w"]] = -1.0
        b[ix["v"]] = 1.0                                      # tyre torque T_t: -T_t on w, +T_t on v
        A[n:2 * n, iT] = Minv @ b
        A[iT, n + ix["w"]] = kt
        A[iT, n + ix["v"]] = -kt
        A[iT, iT] = -v_mps / sigma
    lam = np.linalg.eigvals(A)
    out = sorted({(round(abs(z.imag) / (2 * math.pi), 6), round(-z.real / abs(z), 6))
                  for z in lam if z.imag > 1e-6 * abs(z) and abs(z.imag) > 0.06})
    return [(f, zeta) for f, zeta in out]
