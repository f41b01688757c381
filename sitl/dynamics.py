"""The complete model (paper section 3.6): state derivative and integrator.

:func:`state_derivative` assembles the wrench from :mod:`sitl.rotor`,
:mod:`sitl.flybar`, :mod:`sitl.tail`, :mod:`sitl.fuselage` and :mod:`sitl.ground`
and applies the rigid-body equations of :mod:`sitl.rigid_body`; :func:`integrate`
advances it with classical RK4 at a fixed step, handles the skid contact and the
stands, and reports events. Everything here is numba-compiled, pure and
deterministic: one implementation serves the simulator, trim, linearisation and the
benchmarks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sitl.flybar import flap_acceleration_blade, tilt_quasi_steady, tilt_rates_first_harmonic
from sitl.fuselage import drag_B
from sitl.governor import rotor_speed_rates
from sitl.ground import ground_effect_factor
from sitl.layout import (
    A_BCQ,
    A_BSQ,
    A_FX,
    A_FY,
    A_FZ,
    A_HHUB,
    A_MPHI,
    A_MPSI,
    A_MTHETA,
    A_OMR,
    A_T,
    A_TT,
    A_VI,
    EV_BLOWUP,
    EV_HARD_LANDING,
    EV_LIFTOFF,
    EV_TOUCHDOWN,
    FID_BLADE,
    N_AUX,
    N_DIST,
    N_STATE,
    P_A_PER_RAD,
    P_ALPHA1,
    P_ALPHA2,
    P_ALPHA3,
    P_ALPHA4,
    P_AREA_M2,
    P_AZIMUTH_ON,
    P_B_TIP,
    P_C_M,
    P_CDA_X_M2,
    P_CDA_Y_M2,
    P_CDA_Z_M2,
    P_CG_HEIGHT_LANDED_M,
    P_COMPLIANCE_ON,
    P_DRAG_ON,
    P_FLYBAR_FIRST_HARMONIC,
    P_FLYBAR_ON,
    P_G_M_S2,
    P_GROUND_EFFECT_ON,
    P_GROUND_EFFECT_STRENGTH,
    P_H_R_M,
    P_HARD_LANDING_SPEED_M_S,
    P_HINGE_OFFSET_ON,
    P_I_R_KG_M2,
    P_I_XX_KG_M2,
    P_I_YY_KG_M2,
    P_I_ZZ_KG_M2,
    P_K4_PER_S2,
    P_K5_PER_S,
    P_K6_PER_S2,
    P_K_G_NMS,
    P_K_GOV_NMS_PER_RAD,
    P_K_M_NM_PER_DEG,
    P_K_T_N,
    P_K_TAIL_N_PER_DEG,
    P_KAPPA_NU,
    P_L1_M,
    P_L2_M,
    P_L3_M,
    P_L4_M,
    P_L5_M,
    P_L6_M,
    P_L7_M,
    P_L8_M,
    P_L9_M,
    P_L_R_M,
    P_L_T_M,
    P_MASS_KG,
    P_MOTOR_TORQUE_ON,
    P_N_BLADES,
    P_OMEGA_N_COLL_RAD_S,
    P_OMEGA_N_CYC_RAD_S,
    P_OMEGA_N_TAIL_RAD_S,
    P_OMEGA_RAD_S,
    P_OMEGA_SET_RAD_S,
    P_P1_PER_S2,
    P_P2_PER_M,
    P_P3_N,
    P_Q_MAX_NM,
    P_R_M,
    P_RATE_MAX_COLL_DEG_S,
    P_RATE_MAX_CYC_M_S,
    P_RATE_MAX_TAIL_DEG_S,
    P_RHO_KG_M3,
    P_ROTOR_SPEED_ON,
    P_SERVO_DYN_ON,
    P_SERVO_LAG_COLL,
    P_SERVO_LAG_CYC,
    P_SERVO_LAG_TAIL,
    P_SERVO_ON,
    P_SERVO_TAU_S,
    P_TAIL_GYRO_ON,
    P_TAIL_SIDE_FORCE_ON,
    P_TAU_GOV_S,
    P_TIP_OVER_RAD,
    P_WIND_D_M_S,
    P_WIND_E_M_S,
    P_WIND_N_M_S,
    P_WIND_ON,
    P_ZETA_SERVO,
    STAND_FREE,
    STAND_HEAVE,
    STAND_PITCH,
    STAND_ROLL,
    STAND_YAW,
    X_BC,
    X_BETA,
    X_BETAD,
    X_BS,
    X_EUL,
    X_OMG,
    X_OMR,
    X_POS,
    X_QM,
    X_SERVO,
    X_SPOS,
    X_SRATE,
    X_TH0,
    X_TH0D,
    X_VEL,
    X_XI,
)
from sitl.rigid_body import angular_acceleration_B, euler_rates_from_trig, linear_acceleration_I, rotation_into
from sitl.rotor import (
    cyclic_moments_averaged,
    cyclic_moments_blade,
    hub_velocity_B,
    swashplate,
    thrust_and_inflow,
)
from sitl.servo import servo_rates
from sitl.tail import motor_torque, tail_thrust, yaw_moment

DEG = math.pi / 180.0


@njit(cache=True, error_model="numpy")
def servo_lagged(kp, i):
    """True when command i (delta_phi, delta_theta, delta_o, delta_psi) goes through the servo_delay lag."""
    if kp[P_SERVO_ON] < 0.5:
        return False
    if i < 2:
        return kp[P_SERVO_LAG_CYC] > 0.5
    if i == 2:
        return kp[P_SERVO_LAG_COLL] > 0.5
    return kp[P_SERVO_LAG_TAIL] > 0.5


@njit(cache=True, error_model="numpy")
def state_derivative(x, u, kp, fidelity, stand, armed, dist_B, xdot, aux, R_IB):
    """Write dx/dt into ``xdot`` and auxiliary outputs into ``aux``.

    x: state (sitl.layout.STATE_FIELDS); u: pilot commands (delta_phi_m,
    delta_theta_m, delta_o_deg, delta_psi_deg); kp: kernel parameters; armed: 0/1
    (disarmed: rotor stopped, no thrust, no rotor or tail moments);
    dist_B: external moment (3, N m) then force (3, N), body frame, optionally followed by
    the gust velocity in I (3, m/s, NED) that the wind effect adds to its steady wind
    (sitl.layout.N_DIST; a 6-element vector means no gust);
    R_IB: 3x3 scratch array (receives the rotation matrix).
    """
    for i in range(N_STATE):
        xdot[i] = 0.0
    phi, theta, psi = x[X_EUL], x[X_EUL + 1], x[X_EUL + 2]
    p, q, r = x[X_OMG], x[X_OMG + 1], x[X_OMG + 2]
    omega_B = (p, q, r)
    cph, sph, cth, _sth = rotation_into(phi, theta, psi, R_IB)
    v_I = (x[X_VEL], x[X_VEL + 1], x[X_VEL + 2])
    v_B = (R_IB[0, 0] * v_I[0] + R_IB[1, 0] * v_I[1] + R_IB[2, 0] * v_I[2],
           R_IB[0, 1] * v_I[0] + R_IB[1, 1] * v_I[1] + R_IB[2, 1] * v_I[2],
           R_IB[0, 2] * v_I[0] + R_IB[1, 2] * v_I[1] + R_IB[2, 2] * v_I[2])
    spinning = armed > 0.5

    # --- rotor speed (effect rotor_speed): a state under the governor, else the paper's constant Omega
    Omega0 = kp[P_OMEGA_RAD_S]
    rotor_speed = kp[P_ROTOR_SPEED_ON] > 0.5
    if rotor_speed:
        Omega = x[X_OMR]
        if Omega < 0.01 * Omega0:
            Omega = 0.01 * Omega0       # numerical guard: the aerodynamic terms divide by Omega
        spd2 = (Omega / Omega0) * (Omega / Omega0)   # thrust, flybar and cyclic moments, tail: ~ Omega^2
    else:
        Omega = Omega0
        spd2 = 1.0

    # --- servos (effect servo_delay): first-order lag from commands to swashplate, on the servos of `axes`
    #     (the others follow the command: their state is set to it after each step)
    if kp[P_SERVO_ON] > 0.5:
        d_phi, d_theta, d_o, d_psi = u[0], u[1], u[2], u[3]
        for i in range(4):
            if servo_lagged(kp, i):
                xdot[X_SERVO + i] = (u[i] - x[X_SERVO + i]) / kp[P_SERVO_TAU_S]
        if kp[P_SERVO_LAG_CYC] > 0.5:
            d_phi, d_theta = x[X_SERVO], x[X_SERVO + 1]
        if kp[P_SERVO_LAG_COLL] > 0.5:
            d_o = x[X_SERVO + 2]
        if kp[P_SERVO_LAG_TAIL] > 0.5:
            d_psi = x[X_SERVO + 3]
    else:
        d_phi, d_theta, d_o, d_psi = u[0], u[1], u[2], u[3]
    # --- servo rate limit and 2nd-order bandwidth (effect servo_dynamics), after the lag
    if kp[P_SERVO_DYN_ON] > 0.5:
        zeta = kp[P_ZETA_SERVO]
        xdot[X_SPOS], xdot[X_SRATE] = servo_rates(d_phi, x[X_SPOS], x[X_SRATE], kp[P_RATE_MAX_CYC_M_S],
                                                  kp[P_OMEGA_N_CYC_RAD_S], zeta)
        xdot[X_SPOS + 1], xdot[X_SRATE + 1] = servo_rates(d_theta, x[X_SPOS + 1], x[X_SRATE + 1],
                                                          kp[P_RATE_MAX_CYC_M_S], kp[P_OMEGA_N_CYC_RAD_S], zeta)
        xdot[X_SPOS + 2], xdot[X_SRATE + 2] = servo_rates(d_o, x[X_SPOS + 2], x[X_SRATE + 2],
                                                          kp[P_RATE_MAX_COLL_DEG_S], kp[P_OMEGA_N_COLL_RAD_S], zeta)
        xdot[X_SPOS + 3], xdot[X_SRATE + 3] = servo_rates(d_psi, x[X_SPOS + 3], x[X_SRATE + 3],
                                                          kp[P_RATE_MAX_TAIL_DEG_S], kp[P_OMEGA_N_TAIL_RAD_S], zeta)
        d_phi, d_theta, d_o, d_psi = x[X_SPOS], x[X_SPOS + 1], x[X_SPOS + 2], x[X_SPOS + 3]

    # --- air-relative velocity (effect wind): steady wind plus the gust input, NED
    if kp[P_WIND_ON] > 0.5:
        wN, wE, wD = kp[P_WIND_N_M_S], kp[P_WIND_E_M_S], kp[P_WIND_D_M_S]
        if dist_B.shape[0] >= 9:
            wN += dist_B[6]
            wE += dist_B[7]
            wD += dist_B[8]
        va = (v_I[0] - wN, v_I[1] - wE, v_I[2] - wD)
        v_air_B = (R_IB[0, 0] * va[0] + R_IB[1, 0] * va[1] + R_IB[2, 0] * va[2],
                   R_IB[0, 1] * va[0] + R_IB[1, 1] * va[1] + R_IB[2, 1] * va[2],
                   R_IB[0, 2] * va[0] + R_IB[1, 2] * va[1] + R_IB[2, 2] * va[2])
    else:
        v_air_B = v_B

    # --- collective pitch with linkage compliance, eq. (19)
    if kp[P_COMPLIANCE_ON] > 0.5:
        theta_o = x[X_TH0]
        xdot[X_TH0] = x[X_TH0D]
        xdot[X_TH0D] = kp[P_K4_PER_S2] * d_o * DEG - kp[P_K5_PER_S] * x[X_TH0D] - kp[P_K6_PER_S2] * theta_o
    else:
        theta_o = d_o * DEG

    # --- inflow and thrust, eqs. (6)-(8), (20), ground effect
    l_r = kp[P_L_R_M] if kp[P_HINGE_OFFSET_ON] > 0.5 else 0.0
    h_r = kp[P_H_R_M]
    vq = hub_velocity_B(omega_B, v_air_B, l_r, h_r)                              # eq. (6), air-relative
    hub_z_I = x[X_POS + 2] + R_IB[2, 0] * l_r - R_IB[2, 2] * h_r
    hub_height = -hub_z_I
    T = 0.0
    v_i = 0.0
    if spinning:
        T, v_i, _lam = thrust_and_inflow(theta_o, vq[0], vq[1], vq[2], kp[P_K_T_N] * spd2, kp[P_B_TIP], kp[P_R_M],
                                          Omega, kp[P_RHO_KG_M3], kp[P_AREA_M2], kp[P_KAPPA_NU], aux[A_VI])
        if kp[P_GROUND_EFFECT_ON] > 0.5:
            T *= ground_effect_factor(hub_height, kp[P_R_M], kp[P_GROUND_EFFECT_STRENGTH])

    # --- tail rotor, gyro and motor torque, eqs. (23)-(25)
    T_T = 0.0
    M_psi = 0.0
    tau_m = 0.0
    if spinning:
        T_T = tail_thrust(d_psi, kp[P_K_TAIL_N_PER_DEG] * spd2)                  # eq. (24), tail geared to Omega
        K_g = kp[P_K_G_NMS] if kp[P_TAIL_GYRO_ON] > 0.5 else 0.0
        M_psi = yaw_moment(T_T, kp[P_L_T_M], r, K_g)                             # eq. (25)
        if kp[P_MOTOR_TORQUE_ON] > 0.5:
            if rotor_speed:
                tau_m = -x[X_QM]                                                 # reaction of the motor torque
            else:
                tau_m = motor_torque(d_o, kp[P_K_M_NM_PER_DEG])                  # eq. (23)
        if rotor_speed:
            xdot[X_OMR], xdot[X_QM], _Q_load = rotor_speed_rates(
                x[X_OMR], x[X_QM], d_o, Omega0, kp[P_OMEGA_SET_RAD_S], kp[P_K_GOV_NMS_PER_RAD], kp[P_TAU_GOV_S],
                kp[P_Q_MAX_NM], kp[P_I_R_KG_M2], kp[P_K_M_NM_PER_DEG])

    # --- flybar tilt and cyclic moments, eqs. (9)-(18), (21)-(22), (27)
    flybar = kp[P_FLYBAR_ON] > 0.5
    P1, P2 = kp[P_P1_PER_S2] * spd2, kp[P_P2_PER_M]      # P1 ~ Omega^2 (section 4.1)
    a1, a2 = kp[P_ALPHA1], kp[P_ALPHA2]
    bc_qs, bs_qs = tilt_quasi_steady(d_phi, d_theta, p, q, r, P1, P2, a1, a2, Omega)
    M_phi = 0.0
    M_theta = 0.0
    if spinning:
        if fidelity == FID_BLADE:
            beta = x[X_BETA] if flybar else 0.0
            M_phi, M_theta = cyclic_moments_blade(
                d_phi, d_theta, beta, x[X_XI], p, q, kp[P_N_BLADES], kp[P_RHO_KG_M3], kp[P_A_PER_RAD],
                kp[P_C_M], kp[P_R_M], kp[P_B_TIP], Omega, kp[P_ALPHA3], kp[P_ALPHA4],
                kp[P_L1_M], kp[P_L2_M], kp[P_L3_M], kp[P_L4_M], kp[P_L8_M], kp[P_L9_M])
        else:
            if not flybar:
                bc, bs = 0.0, 0.0
            elif kp[P_FLYBAR_FIRST_HARMONIC] > 0.5:
                bc, bs = x[X_BC], x[X_BS]
            else:
                bc, bs = bc_qs, bs_qs
            M_phi, M_theta = cyclic_moments_averaged(
                d_phi, d_theta, bc, bs, p, q, kp[P_P3_N] * spd2, kp[P_ALPHA3], kp[P_ALPHA4],
                kp[P_L1_M], kp[P_L2_M], kp[P_L3_M], kp[P_L4_M], kp[P_L8_M], kp[P_L9_M], Omega)

    # --- fuselage drag, eq. (3)
    Dx, Dy, Dz = 0.0, 0.0, 0.0
    if kp[P_DRAG_ON] > 0.5:
        Dx, Dy, Dz = drag_B(v_air_B, kp[P_RHO_KG_M3], kp[P_CDA_X_M2], kp[P_CDA_Y_M2], kp[P_CDA_Z_M2])

    # --- body force and torque, eqs. (3)-(4)
    m = kp[P_MASS_KG]
    mg = m * kp[P_G_M_S2]
    side = T_T if kp[P_TAIL_SIDE_FORCE_ON] > 0.5 else 0.0
    fa0 = -Dx + dist_B[3]
    fa1 = -Dy - side + dist_B[4]
    fa2 = -Dz - T + dist_B[5]
    f_B = (fa0 + R_IB[2, 0] * mg, fa1 + R_IB[2, 1] * mg, fa2 + R_IB[2, 2] * mg)   # + R_IB^T [0 0 mg], eq. (3)
    tau_B = (M_phi + dist_B[0],                                                   # eq. (4)
             M_theta - T * l_r + dist_B[1],
             M_psi + tau_m + dist_B[2])

    # --- rigid body, eq. (5)
    acc_I = linear_acceleration_I(R_IB, f_B, m)
    eul_dot = euler_rates_from_trig(cph, sph, cth, math.tan(theta), omega_B)   # eq. (1), the rotation's trig
    wd = angular_acceleration_B(omega_B, tau_B, kp[P_I_XX_KG_M2], kp[P_I_YY_KG_M2], kp[P_I_ZZ_KG_M2])
    wdx, wdy = wd[0], wd[1]
    for i in range(3):
        xdot[X_POS + i] = v_I[i]
        xdot[X_VEL + i] = acc_I[i]
        xdot[X_EUL + i] = eul_dot[i]
        xdot[X_OMG + i] = wd[i]

    # --- stands (Fig. 11): only one degree of freedom moves
    if stand != STAND_FREE:
        keep_pos = stand == STAND_HEAVE
        for i in range(3):
            if not (keep_pos and i == 2):
                xdot[X_POS + i] = 0.0
                xdot[X_VEL + i] = 0.0
        for i in range(3):
            if not ((stand == STAND_ROLL and i == 0) or (stand == STAND_PITCH and i == 1)
                    or (stand == STAND_YAW and i == 2)):
                xdot[X_EUL + i] = 0.0
                xdot[X_OMG + i] = 0.0
        wdx = xdot[X_OMG]
        wdy = xdot[X_OMG + 1]

    # --- rotor azimuth and flybar states
    if spinning and (fidelity == FID_BLADE or kp[P_AZIMUTH_ON] > 0.5):
        xdot[X_XI] = Omega
    if spinning and flybar:
        if fidelity == FID_BLADE:
            _dc, d_fly = swashplate(d_phi, d_theta, x[X_XI], kp[P_L8_M], kp[P_L9_M])
            xdot[X_BETA] = x[X_BETAD]
            xdot[X_BETAD] = flap_acceleration_blade(x[X_BETA], x[X_BETAD], x[X_XI], omega_B, (wdx, wdy, 0.0), d_fly,
                                                    P1, a1, a2, kp[P_L5_M], kp[P_L6_M], kp[P_L7_M], Omega)
        elif kp[P_FLYBAR_FIRST_HARMONIC] > 0.5:
            xdot[X_BC], xdot[X_BS] = tilt_rates_first_harmonic(
                x[X_BC], x[X_BS], d_phi, d_theta, p, q, r, wdx, wdy, P1, P2, a1, a2, Omega)

    aux[A_T] = T
    aux[A_TT] = T_T
    aux[A_VI] = v_i
    aux[A_MPHI] = M_phi
    aux[A_MTHETA] = M_theta
    aux[A_MPSI] = M_psi + tau_m
    aux[A_FX] = fa0 / m
    aux[A_FY] = fa1 / m
    aux[A_FZ] = fa2 / m
    aux[A_BCQ] = bc_qs
    aux[A_BSQ] = bs_qs
    aux[A_HHUB] = hub_height
    aux[A_OMR] = Omega


@njit(cache=True, error_model="numpy")
def rk4_step(x, u, kp, fidelity, stand, armed, dist_B, dt, k1, k2, k3, k4, xt, aux, R):
    """One classical RK4 step of :func:`state_derivative`, in place on ``x``.

    k1..k4, xt (state-sized), aux (N_AUX) and R (3x3) are scratch arrays. Public so that
    replays (sysid.discrepancy.kernels) integrate exactly as the simulator does.
    """
    n = x.shape[0]
    state_derivative(x, u, kp, fidelity, stand, armed, dist_B, k1, aux, R)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k1[i]
    state_derivative(xt, u, kp, fidelity, stand, armed, dist_B, k2, aux, R)
    for i in range(n):
        xt[i] = x[i] + 0.5 * dt * k2[i]
    state_derivative(xt, u, kp, fidelity, stand, armed, dist_B, k3, aux, R)
    for i in range(n):
        xt[i] = x[i] + dt * k3[i]
    state_derivative(xt, u, kp, fidelity, stand, armed, dist_B, k4, aux, R)
    for i in range(n):
        x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, error_model="numpy")
def _clamp_landed(x, xprev, stand, cg_height):
    """Resting on the skids: friction holds the position and heading of the previous step."""
    x[X_POS + 2] = -cg_height
    x[X_VEL + 2] = 0.0
    if stand == STAND_FREE:
        x[X_POS] = xprev[X_POS]
        x[X_POS + 1] = xprev[X_POS + 1]
        x[X_EUL + 2] = xprev[X_EUL + 2]
        x[X_VEL] = 0.0
        x[X_VEL + 1] = 0.0
        x[X_EUL] = 0.0
        x[X_EUL + 1] = 0.0
        for i in range(3):
            x[X_OMG + i] = 0.0


@njit(cache=True, error_model="numpy")
def integrate(x, u, kp, fidelity, stand, armed, dist_B, dt, n_steps, contact, landed, events, aux):
    """Advance ``x`` in place by ``n_steps`` RK4 steps of ``dt`` seconds.

    contact: 1 if the skid contact is active (free flight and the heave stand).
    landed: 1-element int array, the contact state, updated in place.
    events: (k, 3) float array; each row (code, step index, value) for liftoff,
    touchdown (value: sink rate m/s), hard landing (value: sink rate) or blow-up.
    Returns the number of events written. On a blow-up the integration stops and
    ``x`` holds the last finite state.
    """
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    xt = np.empty(n)
    xprev = np.empty(n)
    R = np.empty((3, 3))
    n_ev = 0
    max_ev = events.shape[0]
    cg_h = kp[P_CG_HEIGHT_LANDED_M]
    quasi = kp[P_FLYBAR_FIRST_HARMONIC] < 0.5 and fidelity != FID_BLADE
    for step in range(n_steps):
        for i in range(n):
            xprev[i] = x[i]
        if contact and landed[0] == 1:
            # lift off once the net vertical force points up
            state_derivative(x, u, kp, fidelity, stand, armed, dist_B, k1, aux, R)
            if k1[X_VEL + 2] < 0.0:
                landed[0] = 0
                if n_ev < max_ev:
                    events[n_ev, 0] = EV_LIFTOFF
                    events[n_ev, 1] = step
                    events[n_ev, 2] = 0.0
                    n_ev += 1
        rk4_step(x, u, kp, fidelity, stand, armed, dist_B, dt, k1, k2, k3, k4, xt, aux, R)
        for i in range(4):
            if not servo_lagged(kp, i):
                x[X_SERVO + i] = u[i]
        if kp[P_SERVO_DYN_ON] < 0.5:       # ready for the effect to be switched on: at rest at the servo output
            for i in range(4):
                x[X_SPOS + i] = x[X_SERVO + i]
                x[X_SRATE + i] = 0.0
        if kp[P_ROTOR_SPEED_ON] < 0.5:     # the paper's constant Omega and the eq. (23) torque
            x[X_OMR] = kp[P_OMEGA_RAD_S]
            x[X_QM] = kp[P_K_M_NM_PER_DEG] * x[X_SPOS + 2]
        if kp[P_COMPLIANCE_ON] < 0.5:
            x[X_TH0] = u[2] * DEG
            x[X_TH0D] = 0.0
        if x[X_XI] > 2.0 * math.pi:
            x[X_XI] -= 2.0 * math.pi
        if contact:
            if landed[0] == 1:
                _clamp_landed(x, xprev, stand, cg_h)
            elif x[X_POS + 2] >= -cg_h:
                sink = x[X_VEL + 2]
                tilt = max(abs(x[X_EUL]), abs(x[X_EUL + 1]))
                code = EV_TOUCHDOWN
                if sink > kp[P_HARD_LANDING_SPEED_M_S] or tilt > kp[P_TIP_OVER_RAD]:
                    code = EV_HARD_LANDING
                landed[0] = 1
                _clamp_landed(x, xprev, stand, cg_h)
                if n_ev < max_ev:
                    events[n_ev, 0] = code
                    events[n_ev, 1] = step
                    events[n_ev, 2] = sink
                    n_ev += 1
        ok = True
        for i in range(n):
            if not math.isfinite(x[i]) or abs(x[i]) > 1e7:
                ok = False
        if ok and abs(x[X_EUL + 1]) > 1.55:   # Euler singularity of eq. (5) at theta = +-90 deg
            ok = False
        if not ok:
            for i in range(n):
                x[i] = xprev[i]
            if n_ev < max_ev:
                events[n_ev, 0] = EV_BLOWUP
                events[n_ev, 1] = step
                events[n_ev, 2] = 0.0
                n_ev += 1
            return n_ev
    # outputs at the final state (and quasi-steady tilt written into the state)
    state_derivative(x, u, kp, fidelity, stand, armed, dist_B, k1, aux, R)
    if quasi:
        x[X_BC] = aux[A_BCQ] if kp[P_FLYBAR_ON] > 0.5 else 0.0
        x[X_BS] = aux[A_BSQ] if kp[P_FLYBAR_ON] > 0.5 else 0.0
    return n_ev


def derivative(x, u, kp, fidelity, stand, armed, dist_B=None):
    """Python-side convenience: (xdot, aux) at (x, u); ``dist_B`` of 6 or 9 elements (see state_derivative)."""
    xdot = np.zeros(N_STATE)
    aux = np.zeros(N_AUX)
    if dist_B is None:
        dist_B = np.zeros(N_DIST)
    state_derivative(np.asarray(x, float), np.asarray(u, float), kp, fidelity, stand, armed,
                     np.asarray(dist_B, float), xdot, aux, np.empty((3, 3)))
    return xdot, aux
