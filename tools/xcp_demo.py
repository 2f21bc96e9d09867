"""placeholder: filled in step 4"""
SIGNALS = (
    # 8 FLOAT32 (one ODT each) and 12 UBYTE (three fill each ODT): 9 DTO frames per 10 ms
    "in.omega_e", "in.omega_p", "in.T_e", "in.pedal", "in.v_veh", "in.T_ACL_act",
    "out.T_ACL_req", "out.tq_req_value",
    "out.current_gear", "out.target_gear", "out.phase", "out.fault_code", "out.shift_counter",
    "out.tq_req_type", "out.limp", "out.sleeve_target_12", "out.sleeve_target_34",
    "in.acl_state", "in.cl_state", "state.kind",
)
PYXCP_TYPE = {"f32": "F32", "i32": "I32", "u8": "U8"}
