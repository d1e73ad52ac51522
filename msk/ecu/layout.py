"""The ECU array layout shared by every low-level law, the host and the CAN protocol: control modes, and
the slots of the per-muscle gain (``G_*``), setpoint (``S_*``), measurement (``M_*``) and state (``X_*``)
arrays (see :mod:`msk.ecu.low_level`)."""

from __future__ import annotations

# ---- modes -------------------------------------------------------------------------------------------
MODE_OFF = 0          # motor off (0 V)
MODE_VOLTAGE = 1      # open loop: v_A = setpoint[0]
MODE_FORCE_SS = 2     # state-space force control (Section 5.1.2): v_A = -k x + V f_ref, x = (i_A, theta_dot, f)
MODE_FORCE_PD = 3     # PD force control with the feed-forward of Eq. 5.5
MODE_POSITION = 4     # actuator position PD with the feed-forward of Eq. 5.5 (Section 5.1.1, Fig. 5.1b)
MODE_DSC = 5          # dynamic surface control phi_2, phi_3 with filters (Section 6.2); mu -> 0: backstepping

MODE_NAMES = {MODE_OFF: "off", MODE_VOLTAGE: "voltage", MODE_FORCE_SS: "force-ss", MODE_FORCE_PD: "force-pd",
              MODE_POSITION: "position", MODE_DSC: "dsc"}

# ---- array layouts -------------------------------------------------------------------------------------
G = 32  # gains per muscle
G_K0, G_K1, G_K2, G_V = 0, 1, 2, 3          # state-space force gains k (3) and pre-filter V
G_PD_KP, G_PD_KD = 4, 5                     # PD force gains [V/N], [V s/N]
G_FFW = 6                                   # Eq. 5.5 feed-forward coefficient R_A R_S / (c_M c_F r_G) [V/N]
G_POS_KP, G_POS_KD = 7, 8                   # position PD gains [V/rad], [V s/rad]
G_VLIM = 9                                  # voltage limit [V]
G_FMIN, G_FMAX = 10, 11                     # force reference clamp [N]
# 12..31: free for the high-level controllers' own low-level parts (e.g. DSC, see msk.ecu.dsc_ecu)
G_USER = 12

S = 8  # setpoint entries per muscle
S_REF = 0   # force reference [N] (force modes) or spindle angle reference [rad] (position mode) or voltage
# 1..7: law-specific (feed-forward terms etc.)

M = 4  # measurements per muscle
M_THETA, M_THETA_DOT, M_CURRENT, M_FORCE = 0, 1, 2, 3

X = 8  # law state per muscle
X_PREV_ERR = 0   # previous error / measurement of the PD law
X_INIT = 7  # 0 until the law ran once since it was (re)configured
