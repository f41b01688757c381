"""One table for the packed vectors the numba kernels use.

The state vector, the command vector and the kernel parameter vector are packed
from the named fields below; every offset the code uses comes from here, never a
literal index. Names carry units and frames.
"""

from __future__ import annotations


def _offsets(fields):
    out, i = {}, 0
    for name, size in fields:
        out[name] = (i, size)
        i += size
    return out, i


#: State vector of both fidelities. Inertial frame I is NED (z down), as the paper's.
STATE_FIELDS = (
    ("pos_I_m", 3),          # x_I, y_I, z_I (eq. 5 q-coordinates)
    ("vel_I_m_s", 3),        # v_I
    ("euler_rad", 3),        # phi, theta, psi (ZYX)
    ("omega_B_rad_s", 3),    # omega_B
    ("theta_o_rad", 1),      # collective pitch after linkage compliance (eq. 19)
    ("theta_o_dot_rad_s", 1),
    ("beta_c_rad", 1),       # flybar tilt, cos xi component (averaged fidelity)
    ("beta_s_rad", 1),       # flybar tilt, sin xi component (averaged fidelity)
    ("xi_rad", 1),           # rotor azimuth (blade fidelity)
    ("beta_rad", 1),         # flybar flap angle in the rotating frame (blade fidelity)
    ("beta_dot_rad_s", 1),
    ("servo_cmd", 4),        # servo outputs: delta_phi_m, delta_theta_m, delta_o_deg, delta_psi_deg
    # new states are appended, so the offsets above never move
    ("Omega_rotor_rad_s", 1),  # rotor speed (effect rotor_speed)
    ("Q_motor_Nm", 1),         # motor torque on the rotor shaft (effect rotor_speed)
    ("servo_pos", 4),          # servo positions after the rate limit and 2nd-order bandwidth (servo_dynamics)
    ("servo_rate", 4),         # their rates, per second
)
STATE_OFFSETS, N_STATE = _offsets(STATE_FIELDS)

X_POS = STATE_OFFSETS["pos_I_m"][0]
X_VEL = STATE_OFFSETS["vel_I_m_s"][0]
X_EUL = STATE_OFFSETS["euler_rad"][0]
X_OMG = STATE_OFFSETS["omega_B_rad_s"][0]
X_TH0 = STATE_OFFSETS["theta_o_rad"][0]
X_TH0D = STATE_OFFSETS["theta_o_dot_rad_s"][0]
X_BC = STATE_OFFSETS["beta_c_rad"][0]
X_BS = STATE_OFFSETS["beta_s_rad"][0]
X_XI = STATE_OFFSETS["xi_rad"][0]
X_BETA = STATE_OFFSETS["beta_rad"][0]
X_BETAD = STATE_OFFSETS["beta_dot_rad_s"][0]
X_SERVO = STATE_OFFSETS["servo_cmd"][0]
X_OMR = STATE_OFFSETS["Omega_rotor_rad_s"][0]
X_QM = STATE_OFFSETS["Q_motor_Nm"][0]
X_SPOS = STATE_OFFSETS["servo_pos"][0]
X_SRATE = STATE_OFFSETS["servo_rate"][0]

#: Pilot command vector (after the stick mapping, before the servos).
COMMAND_FIELDS = ("delta_phi_m", "delta_theta_m", "delta_o_deg", "delta_psi_deg")
U_DPHI, U_DTHETA, U_DO, U_DPSI = range(4)
N_COMMAND = 4

#: Auxiliary outputs of the kernel (written alongside the state derivative).
AUX_FIELDS = (
    "thrust_N", "tail_thrust_N", "v_i_m_s", "M_phi_Nm", "M_theta_Nm", "M_psi_Nm",
    "specific_force_B_x", "specific_force_B_y", "specific_force_B_z",
    "beta_c_qs_rad", "beta_s_qs_rad", "height_hub_m", "Omega_rotor_rad_s",
)
A_T, A_TT, A_VI, A_MPHI, A_MTHETA, A_MPSI, A_FX, A_FY, A_FZ, A_BCQ, A_BSQ, A_HHUB, A_OMR = range(13)
N_AUX = len(AUX_FIELDS)

#: Kernel parameter vector, filled by :func:`sitl.params.kernel_vector` from the
#: loaded parameters and their derived values.
KERNEL_FIELDS = (
    "mass_kg", "g_m_s2", "rho_kg_m3", "I_xx_kg_m2", "I_yy_kg_m2", "I_zz_kg_m2",
    "n_blades", "a_per_rad", "B_tip", "c_m", "R_m", "Omega_rad_s",
    "k_T_N",              # (n/2) a c rho pi R^3 Omega^2 of eq. (20)
    "area_m2",            # rotor disc area, momentum theory
    "kappa_nu",           # descent-ratio correction in eq. (8)
    "P1_per_s2", "P2_per_m", "P3_N",   # section 4.1 groups
    "alpha1", "alpha2", "alpha3", "alpha4",
    "L1_m", "L2_m", "L3_m", "L4_m", "L5_m", "L6_m", "L7_m", "L8_m", "L9_m",
    "h_r_m", "l_r_m",
    "L_T_m", "k_tail_N_per_deg",
    # effects (flags 0/1 and their parameters)
    "flybar_on", "flybar_first_harmonic",
    "compliance_on", "K4_per_s2", "K5_per_s", "K6_per_s2",
    "ground_effect_on", "ground_effect_strength",
    "tail_gyro_on", "K_g_Nms",
    "motor_torque_on", "K_m_Nm_per_deg",
    "hinge_offset_on",
    "drag_on", "CdA_x_m2", "CdA_y_m2", "CdA_z_m2",
    "tail_side_force_on",
    "servo_on", "servo_tau_s",
    # ground contact
    "cg_height_landed_m", "hard_landing_speed_m_s", "tip_over_rad",
    # effects added later (appended, so the indices above never move)
    "rotor_speed_on", "I_R_kg_m2", "Omega_set_rad_s", "K_gov_Nms_per_rad", "tau_gov_s", "Q_max_Nm",
    "wind_on", "wind_N_m_s", "wind_E_m_s", "wind_D_m_s",
    "servo_dyn_on", "rate_max_cyc_m_s", "rate_max_coll_deg_s", "rate_max_tail_deg_s",
    "omega_n_cyc_rad_s", "omega_n_coll_rad_s", "omega_n_tail_rad_s", "zeta_servo",
    "azimuth_on",         # integrate the rotor azimuth xi in the averaged fidelity too (vibration phase)
    "servo_lag_cyc", "servo_lag_coll", "servo_lag_tail",   # which servos the servo_delay lag acts on (0/1)
)
KERNEL_INDEX = {name: i for i, name in enumerate(KERNEL_FIELDS)}
N_KERNEL = len(KERNEL_FIELDS)

#: Length of the kernel's external-input vector ``dist_B``: body moment (3, N m), body force
#: (3, N), then the gust velocity in I (3, m/s, NED) that the wind effect adds to its steady
#: wind. A 6-element vector (no gust) is accepted too.
N_DIST = 9

#: Stand codes (Fig. 11): which degree of freedom is free.
STANDS = ("free", "roll", "pitch", "yaw", "heave")
STAND_FREE, STAND_ROLL, STAND_PITCH, STAND_YAW, STAND_HEAVE = range(5)

#: Fidelity codes.
FIDELITIES = ("averaged", "blade")
FID_AVERAGED, FID_BLADE = range(2)

#: Event codes the integrator reports.
EV_NONE, EV_LIFTOFF, EV_TOUCHDOWN, EV_HARD_LANDING, EV_BLOWUP = range(5)

# Kernel parameter indices (generated from KERNEL_FIELDS; tests check they agree).
P_MASS_KG = 0
P_G_M_S2 = 1
P_RHO_KG_M3 = 2
P_I_XX_KG_M2 = 3
P_I_YY_KG_M2 = 4
P_I_ZZ_KG_M2 = 5
P_N_BLADES = 6
P_A_PER_RAD = 7
P_B_TIP = 8
P_C_M = 9
P_R_M = 10
P_OMEGA_RAD_S = 11
P_K_T_N = 12
P_AREA_M2 = 13
P_KAPPA_NU = 14
P_P1_PER_S2 = 15
P_P2_PER_M = 16
P_P3_N = 17
P_ALPHA1 = 18
P_ALPHA2 = 19
P_ALPHA3 = 20
P_ALPHA4 = 21
P_L1_M = 22
P_L2_M = 23
P_L3_M = 24
P_L4_M = 25
P_L5_M = 26
P_L6_M = 27
P_L7_M = 28
P_L8_M = 29
P_L9_M = 30
P_H_R_M = 31
P_L_R_M = 32
P_L_T_M = 33
P_K_TAIL_N_PER_DEG = 34
P_FLYBAR_ON = 35
P_FLYBAR_FIRST_HARMONIC = 36
P_COMPLIANCE_ON = 37
P_K4_PER_S2 = 38
P_K5_PER_S = 39
P_K6_PER_S2 = 40
P_GROUND_EFFECT_ON = 41
P_GROUND_EFFECT_STRENGTH = 42
P_TAIL_GYRO_ON = 43
P_K_G_NMS = 44
P_MOTOR_TORQUE_ON = 45
P_K_M_NM_PER_DEG = 46
P_HINGE_OFFSET_ON = 47
P_DRAG_ON = 48
P_CDA_X_M2 = 49
P_CDA_Y_M2 = 50
P_CDA_Z_M2 = 51
P_TAIL_SIDE_FORCE_ON = 52
P_SERVO_ON = 53
P_SERVO_TAU_S = 54
P_CG_HEIGHT_LANDED_M = 55
P_HARD_LANDING_SPEED_M_S = 56
P_TIP_OVER_RAD = 57
P_ROTOR_SPEED_ON = 58
P_I_R_KG_M2 = 59
P_OMEGA_SET_RAD_S = 60
P_K_GOV_NMS_PER_RAD = 61
P_TAU_GOV_S = 62
P_Q_MAX_NM = 63
P_WIND_ON = 64
P_WIND_N_M_S = 65
P_WIND_E_M_S = 66
P_WIND_D_M_S = 67
P_SERVO_DYN_ON = 68
P_RATE_MAX_CYC_M_S = 69
P_RATE_MAX_COLL_DEG_S = 70
P_RATE_MAX_TAIL_DEG_S = 71
P_OMEGA_N_CYC_RAD_S = 72
P_OMEGA_N_COLL_RAD_S = 73
P_OMEGA_N_TAIL_RAD_S = 74
P_ZETA_SERVO = 75
P_AZIMUTH_ON = 76
P_SERVO_LAG_CYC = 77
P_SERVO_LAG_COLL = 78
P_SERVO_LAG_TAIL = 79
