"""Plant.advance keeps the locals of its steps numbered below 256 (docs/performance.md:
CPython pays an EXTENDED_ARG at every use of a local numbered 256 or more). The block at
the top of advance that never runs names them first; a local added to the steps that is
not in it goes to the end of the numbering."""
from plant.model import Plant

# locals of every driving step (tyres, driving solve, Euler, vehicle, mount, backlash)
HOT = ("ud", "un", "rd", "rn", "q_", "t_", "X_d", "T_sd", "r0", "rel_m", "Td", "A2", "Tla",
       "Tlb", "ww_n", "ws_n", "wp_n", "we_n", "mP", "mS", "mW", "w_b", "b_phi", "b_w", "wV_n",
       "wN_n", "T_on", "aV", "e_max", "e_min", "T_ped", "T_isc", "T_air", "T_ecu", "cap_ct",
       "has_m", "has_bl", "seg_lo", "seg_hi")


def test_the_steps_locals_need_no_extended_arg():
    names = Plant.advance.__code__.co_varnames
    late = [n for n in HOT if names.index(n) >= 256]
    assert not late, f"locals numbered >= 256 in Plant.advance: {late}"
