"""Column layouts of the arrays the batched kernels share: state, parameters, reference tables,
per-vehicle reference meta, config, and the observation, info and reward rows.

A public, stable naming of every column (python-control's "named signals"): code outside the
package (the scripted controllers' compiled laws, analysis scripts) addresses the arrays through
these names, never through literal positions. Plain integer constants, so numba folds them in at
compile time.
"""

from __future__ import annotations

import math

# --- state S[i, :] -------------------------------------------------------------------------
S_X, S_Y, S_PSI, S_VY, S_R, S_VX = 0, 1, 2, 3, 4, 5  # pose [m, m, rad], body velocities [m/s, rad/s, m/s]
S_K = 6  # control steps since reset [-]
S_SI, S_SW, S_STH = 7, 8, 9  # steering motor current [A], rotor speed [rad/s], rotor angle [rad]
S_DI, S_DW = 10, 11  # drive motor current [A], rotor speed [rad/s]
S_DELTA, S_DRATE = 12, 13  # road-wheel angle [rad] and rate [rad/s]
S_IDX = 14  # fractional reference index of the last projection [-]
S_A0, S_A1 = 15, 16  # previous normalized action (for the control-rate reward term)
S_US, S_UD = 17, 18  # physical inputs applied in the last step (V, or rad and m/s^2 in ideal)
N_STATE = 19

# --- params P[i, :] ------------------------------------------------------------------------
P_M, P_IZ, P_LF, P_LR, P_CF, P_CR = 0, 1, 2, 3, 4, 5
P_MU, P_DMAX, P_AMAX, P_RW, P_CRR, P_KAERO = 6, 7, 8, 9, 10, 11  # P_KAERO = rho Cd A / 2 [kg/m]
P_KP, P_KD = 12, 13  # steering servo gains
P_SR, P_SKB, P_SN, P_SV, P_SI = 14, 15, 16, 17, 18  # steering motor R, kb, N, Vmax, Imax
P_DR, P_DKB, P_DN, P_DV, P_DI = 19, 20, 21, 22, 23  # drive motor R, kb, N, Vmax, Imax
P_SAD = 24  # steering ZOH: Ad (3x3, row-major) over [i, w, theta], then Bd (3)
P_SBD = P_SAD + 9
P_DAD = P_SBD + 3  # drive ZOH: Ad (2x2) over [i, w], Bd (2), Ed (2, load torque)
P_DBD = P_DAD + 4
P_DED = P_DBD + 2
P_DB = P_DED + 2  # drive motor viscous friction [N m s/rad]
P_INV_M, P_INV_IZ, P_INV_L = P_DB + 1, P_DB + 2, P_DB + 3  # 1/m, 1/Iz, 1/(lf + lr): multiply, not divide
P_SL, P_SJ, P_SB = P_INV_L + 1, P_INV_L + 2, P_INV_L + 3  # steering motor L [H], J [kg m^2], b [N m s/rad]
P_DL, P_DJ = P_INV_L + 4, P_INV_L + 5  # drive motor L [H], J with the vehicle reflected [kg m^2]
P_SREAL, P_DREAL = P_INV_L + 6, P_INV_L + 7  # 1 if the motor's (i, w) modes are real and distinct
# the motors' constants for the kernels, per motor (steering from P_SMC, drive from P_DMC), computed
# once in dynamics.pack_params with the very operations the kernels would repeat on every step
MC_A11, MC_A12, MC_A21, MC_A22 = 0, 1, 2, 3  # A over (i, w): -R/L, -kb/L, kb/J, -b/J [1/s, ...]
MC_DEN = 4  # R b + kb^2: the steady state's denominator
MC_S, MC_M11, MC_D2, MC_Q = 5, 6, 7, 8  # tr A / 2, (a11 - a22) / 2, m11^2 + a12 a21, sqrt|d2|
MC_DET, MC_K = 9, 10  # det A, b / J [1/s]
MC_CH, MC_GH = 11, 12  # e^{A h} = e^{s h} (c I + g (A - s I)) over one physics step h: c and g
MC_PHI1, MC_PHI2 = 13, 14  # the current-driven phase's (1 - e^{-k h}) / k and (k h - 1 + e^{-k h}) / k^2
MC_INVQ = 15  # 1 / q (real modes), for the cheap bound on the current over a step
MC_DECAY = 16  # 1 if both modes are real and none grows (the bound's modes move toward 0 over a step)
MC_EP, MC_EM = 17, 18  # real modes: e^{(s + q) h} and e^{(s - q) h}, each mode's factor over a whole step
N_MC = 19
P_SMC = P_DREAL + 1
P_DMC = P_SMC + N_MC
N_PARAMS = P_DMC + N_MC

# --- reference table R[k, :] on a uniform time grid --------------------------------------------
R_X, R_Y, R_PSI, R_PSID, R_PSIDD, R_V, R_VD, R_KAPPA = 0, 1, 2, 3, 4, 5, 6, 7
N_REF = 8

# --- per-vehicle reference meta M[i, :]: which table of the reference bank vehicle i tracks ------
M_OFF, M_LEN = 0, 1  # first row and number of rows of its table in the bank [-]
M_DT = 2  # the table's time step [s]
M_TIMING = 3  # TIMING_TIME or TIMING_PATH
M_CORRIDOR = 4  # terminate beyond this |lateral error| [m]
M_SCEN = 5  # index of its scenario in the env's scenario list [-]
M_PSI0 = 6  # vehicle heading at reset [rad]
N_META = 7

# --- config C[:] ----------------------------------------------------------------------------
C_MODE, C_TYRE, C_NSUB, C_DTSIM, C_DTCTRL = 0, 1, 2, 3, 4
C_HSTEPS, C_WINDOW = 5, 6
C_W0 = 7  # reward weights from here, in REWARD_TERMS order
# (after the observation layout below) curvature preview times [s], then the observation bounds
# low and high

MODE_VOLTAGE, MODE_SETPOINT, MODE_IDEAL = 0, 1, 2
TYRE_ATAN, TYRE_LINEAR, TYRE_SATURATED = 0, 1, 2
TIMING_TIME, TIMING_PATH = 0, 1

# --- observation, info and reward rows ------------------------------------------------------
N_PREVIEW = 5
OBS_FIELDS: tuple[str, ...] = (
    "heading_error",
    "heading_error_rate",
    "speed_error",
    "lateral_error",
    "lateral_error_rate",
    "yaw_rate",
    "lateral_velocity",
    "speed",
    "steer_angle",
    "steer_rate",
    "ref_yaw_rate",
    "ref_yaw_accel",
    "ref_speed",
    "ref_accel",
    *(f"curvature_preview_{j}" for j in range(N_PREVIEW)),
)
OBS_INDEX: dict[str, int] = {name: i for i, name in enumerate(OBS_FIELDS)}
N_OBS = len(OBS_FIELDS)
O_HEADING_ERROR, O_HEADING_ERROR_RATE = OBS_INDEX["heading_error"], OBS_INDEX["heading_error_rate"]
O_SPEED_ERROR, O_LATERAL_ERROR = OBS_INDEX["speed_error"], OBS_INDEX["lateral_error"]
O_LATERAL_ERROR_RATE, O_YAW_RATE = OBS_INDEX["lateral_error_rate"], OBS_INDEX["yaw_rate"]
O_LATERAL_VELOCITY, O_SPEED = OBS_INDEX["lateral_velocity"], OBS_INDEX["speed"]
O_STEER_ANGLE, O_STEER_RATE = OBS_INDEX["steer_angle"], OBS_INDEX["steer_rate"]
O_REF_YAW_RATE, O_REF_YAW_ACCEL = OBS_INDEX["ref_yaw_rate"], OBS_INDEX["ref_yaw_accel"]
O_REF_SPEED, O_REF_ACCEL = OBS_INDEX["ref_speed"], OBS_INDEX["ref_accel"]
O_PREVIEW = OBS_INDEX["curvature_preview_0"]

INFO_FIELDS: tuple[str, ...] = (
    "t", "x", "y", "heading", "speed", "yaw_rate", "steer_angle",
    "heading_error", "speed_error", "lateral_error",
    "x_ref", "y_ref", "heading_ref", "speed_ref", "u_steer", "u_drive", "scenario_id",
)
N_INFO = len(INFO_FIELDS)
INFO_INDEX: dict[str, int] = {name: i for i, name in enumerate(INFO_FIELDS)}
I_T, I_X, I_Y, I_HEADING, I_SPEED = (INFO_INDEX[k] for k in ("t", "x", "y", "heading", "speed"))
I_YAW_RATE, I_STEER_ANGLE = INFO_INDEX["yaw_rate"], INFO_INDEX["steer_angle"]
I_HEADING_ERROR, I_SPEED_ERROR = INFO_INDEX["heading_error"], INFO_INDEX["speed_error"]
I_LATERAL_ERROR, I_X_REF, I_Y_REF = INFO_INDEX["lateral_error"], INFO_INDEX["x_ref"], INFO_INDEX["y_ref"]
I_HEADING_REF, I_SPEED_REF = INFO_INDEX["heading_ref"], INFO_INDEX["speed_ref"]
I_U_STEER, I_U_DRIVE, I_SCENARIO = INFO_INDEX["u_steer"], INFO_INDEX["u_drive"], INFO_INDEX["scenario_id"]

REWARD_TERMS: tuple[str, ...] = ("lateral", "heading", "speed", "effort", "rate", "alive")
N_REWARD = len(REWARD_TERMS)
REWARD_INDEX: dict[str, int] = {name: i for i, name in enumerate(REWARD_TERMS)}
W_LAT, W_HEAD, W_SPEED = REWARD_INDEX["lateral"], REWARD_INDEX["heading"], REWARD_INDEX["speed"]
W_EFFORT, W_RATE, W_ALIVE = REWARD_INDEX["effort"], REWARD_INDEX["rate"], REWARD_INDEX["alive"]
# each tracking term is its error over a scale, capped at 1 and squared (or not: reward_shapes), so every term lies in
# [-weight, 0] and a step kept on the path is always worth more than leaving it (see core.py); the
# scales are the same in every scenario, so a reward means the same on every path of a mix. These
# are the defaults of the ``reward_scales`` key (agv_env.config), in SCALED_TERMS order
REWARD_LATERAL_SCALE = 2.0  # [m]
REWARD_HEADING_SCALE = math.pi  # [rad]: the largest wrapped heading error
REWARD_SPEED_SCALE = 5.0  # [m/s]: the speed term saturates beyond this error
SCALED_TERMS: tuple[str, ...] = ("lateral", "heading", "speed")
# ``reward_shapes``: a tracking term's error ratio squared (the default), as it is, whose slope
# does not vanish at zero error, or its square root, whose slope grows without bound near zero
# (precision near the path pays most)
REWARD_SHAPES: tuple[str, ...] = ("squared", "absolute", "sqrt")
SHAPE_ABSOLUTE = REWARD_SHAPES.index("absolute")  # the kernel's code of a shape is its index here
SHAPE_SQRT = REWARD_SHAPES.index("sqrt")
assert SCALED_TERMS == REWARD_TERMS[:len(SCALED_TERMS)]  # the kernel indexes a term's scale by its W_*
# output row out[i, :]: the info fields, then the reward terms, the reward, and why the vehicle
# terminated at the step (its index in TERMINATIONS, 0 while it goes on), which the kernel decides
OUT_REWARD0 = N_INFO
OUT_REWARD = N_INFO + N_REWARD
OUT_TERMINATION = OUT_REWARD + 1
N_OUT = OUT_TERMINATION + 1
TERMINATIONS: tuple[str, ...] = ("", "corridor", "loss_of_control", "non_finite", "stall")
T_CORRIDOR, T_LOSS_OF_CONTROL, T_NON_FINITE, T_STALL = 1, 2, 3, 4

C_PREVIEW = C_W0 + N_REWARD
C_LO = C_PREVIEW + N_PREVIEW
C_HI = C_LO + N_OBS
C_MAX_HEADING = C_HI + N_OBS  # loss of control beyond this |heading error| [rad] (inf: never)
C_SLIP_TAN = C_MAX_HEADING + 1  # tan of the body slip angle limit [-] (inf: never)
C_MIN_SPEED = C_SLIP_TAN + 1  # stall below this x the reference speed [-] (-inf: never)
C_LANES = C_MIN_SPEED + 1  # vehicles per block of the step, at most BLOCK [-] (a load balance, no result)
C_SCALE0 = C_LANES + 1  # the reward scales from here, in SCALED_TERMS order [m, rad, m/s]
C_SHAPE0 = C_SCALE0 + len(SCALED_TERMS)  # their shapes (SHAPE_*), in the same order
# 1 where vehicles track tables of their own (roads, external paths): the step then loads each
# block's table rows before its physics, so the projection finds them in cache (speed, no result)
C_WARM = C_SHAPE0 + len(SCALED_TERMS)
N_CONFIG = C_WARM + 1
# the step's largest block of vehicles: its body loop is the one the compiler vectorizes, and a
# block's scratch (a few kB) stays in the L1 cache
BLOCK = 64
# the body slip angle atan(vy / vx) is only judged above this speed: near standstill it is not a
# skid but the geometry of a slow turn (and undefined at vx = 0)
SLIP_MIN_SPEED = 1.0  # [m/s]
