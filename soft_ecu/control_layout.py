"""Packed layout of the compiled controller (``soft_ecu.control_kernel``): indices only.

Every array is float64. A law reads its inputs from these arrays and nothing else, so the ECU
node, :class:`~soft_ecu.controller.ClutchController` and the batch closed loop run one law.

``p`` (parameters, built once by ``control_kernel.pack``)::

    [0, N_COMMON)                        common block, the P_* indices below
    [P_LAW_OFF, P_LAW_OFF + P_LAW_N)     the law's own parameters (p[P_LAW_OFF] and p[P_LAW_N]
                                         hold where they start and how many there are)

``tab`` (tables, one flat array; offsets and lengths are in ``p``)::

    f_bar x (n), f_bar y (n)             P_FB_OFF, P_FB_N: mean spring curve (f0 + fc)/2
    f_bar segment slopes (n - 1)         P_FS_OFF: df_bar/dx per segment
    Af x (na), Af y (na)                 P_AF_OFF, P_AF_N: filling area restricted to (xvf, xv_max]
    Ad x (nd), Ad y (nd)                 P_AD_OFF, P_AD_N: dumping area restricted to [0, xvd)
    the law's own tables                 anywhere after; the law's parameters say where

``ref`` (the reference generator's output, one row per Tr): columns R_X, R_V, R_A, R_J
(x*, v*, a*, j*). The step gets the row k of the sample instant and the end k_end of the rows
it may read: a law that previews the reference reads rows k..k_end-1 (clamped at k_end - 1).

``state`` (the controller's memory between samples): S_PENDING is the output held back by the
one-sample computation delay; the law's own state starts at S_LAW.

``out`` (the logged signals of the last sample, O_* below, docs/model.md 7.7): the first N_SIGNALS
are ``controller.SIGNAL_NAMES`` in that order; O_XV_REF is the spool reference of the valve
inversion; a law's own signals start at O_LAW.
"""

LAW_PAPER = 0  #: the paper's backstepping law, docs/model.md 7.2-7.4
LAW_ENHANCED = 1  #: the enhanced law of issue 14 (soft_ecu.enhanced_law)

(P_LAW, P_TS, P_TR, P_DELAY,
 P_M, P_A, P_B, P_V0, P_INV_BETA, P_RL,
 P_KX, P_KP,
 P_KQ, P_P0, P_DELTA_MIN, P_Q_EPS, P_I_MAX, P_I_REST, P_XV_REST, P_XV_MAX, P_K, P_F0, P_KF,
 P_SMOOTH,
 P_FB_OFF, P_FB_N, P_FS_OFF, P_AF_OFF, P_AF_N, P_AD_OFF, P_AD_N,
 P_LAW_OFF, P_LAW_N) = range(33)
N_COMMON = 33

R_X, R_V, R_A, R_J = range(4)

S_PENDING = 0
S_LAW = 1

(O_X_REF, O_V_REF, O_A_REF, O_J_REF, O_X_TILDE, O_P2_REF, O_P2_TILDE, O_XI, O_Q_REF, O_P1_EST,
 O_I_REF, O_I_OUT, O_SAT, O_XV_REF) = range(14)
N_SIGNALS = 13  #: O_X_REF .. O_SAT, the fields of controller.ControllerSample
O_LAW = 14
