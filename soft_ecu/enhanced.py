"""The enhanced clutch controller (issue 14): the paper's cascade with a better model inverted.

Same structure as the paper's law (docs/model.md 7.2-7.7): position loop -> chamber pressure
reference -> pressure loop -> reference flow -> valve inversion -> current. It keeps the
backstepping feedback of 7.6 and changes what is inverted in the feed-forward:

1. **Flow force in the valve inversion.** The spool's static force balance (docs/model.md 2.3) is
   solved for the current with the Bernoulli force of the requested orifice area at the
   estimated pressure drop, filling and dumping sides separately::

       filling:  Kf i* = F0 + k xv* + KB a* (ps - p1_est)        a* = q*/(Cd sqrt(2/rho) sqrt(ps - p1_est))
       dumping:  Kf i* = F0 + k xv* - KB a* (p1_est - p0)        xv* = Af^-1(a*) or Ad^-1(a*)

   (the paper's 7.4 drops the KB term: its spool opens about 0.2 mm less than asked).
2. **Hysteresis branch.** The spring force is taken on the branch of the reference's direction,
   chosen smoothly: ``f_s(x, v) = (1+s)/2 f0(x) + (1-s)/2 fc(x)``, ``s = tanh(v/v_branch)``
   (the paper uses the mean f_bar, leaving a static error of (f0 - fc)/(2 kx)). Its derivative
   (the jump of s across a reversal) is part of the feed-forward flow below.
3. **Feed-forward flow as a volume over the coming interval.** With the pressure the reference
   needs, ``P*(t) = (f_s(x*, v*) + b v* + m a*)/A``, the flow the valve must pass over the
   window [t_k + tau, t_k + tau + Ts] is the oil volume the piston and the compliances take over
   that window, divided by its length::

       q_ff = [ A (x*_2 - x*_1) + (Vc(x*_mid)/beta + Cl) (P*_2 - P*_1) ] / Ts       (_1, _2: window ends)

   - the average over the sample interval matters at Ts = 10 ms (the held command acts over the
     whole interval; the paper's value at the sample instant does not);
   - the line's compliance Cl = pi r0^2 l/beta_e is in the feed-forward only: the line must be
     pressurised with the chamber (lf: Cl is twice the chamber's Vc/beta). In the feedback it
     destabilises the loop above w_x of about 80 rad/s on the long flexible line;
   - the preview tau (6 ms, of the order of the spool's slow pole 1/152 s plus the current loop)
     compensates the valve's lag, which the static inversion ignores.
4. **Feedback of the paper, gains of its own, integral action per branch.** With the measured x
   and the reference at t_k::

       x~    = x_m - x*
       p2*   = ( f_s(x_m, v*) + b v* + m a* - kx x~ + z ) / A
       p2~   = p2_m - p2*
       q*    = q_ff - kp (Vc(x_m)/beta) p2~
       z     = (1+s)/2 z_open + (1-s)/2 z_close,   z_branch -= ki x~ Ts (weighted by its share)

   The two integrators learn an unmodelled force (spring, hysteresis width, flow errors) of
   their own branch, only while |v*| > v_branch (no hunting on a stuck piston) and never after
   a saturated sample (anti-windup); each is limited to +-z_max.
5. **Inversion at the pressure of the window**: p1_est = p2_m + (P*_1 + P*_2)/2 - P*(t_k) + Rl q*.
6. **Computation delay** (optional): the command goes out one sample late; the look-ahead grows
   by Ts and the pressure error is predicted over the delay with the feedback flow still
   pending, ``p2~ += q_fb,pending Ts/(Vc/beta)``.
7. **Rest dead-band.** While the reference rests (q_ff = 0, |v*| <= v_branch), |p2~| below
   50 kPa (entered below 25 kPa) gives q* = 0: the valve stays in its dead zone instead of
   chattering between its filling and dumping edges on sensor noise.

Gains (`enhanced_gains`): ``w_x = min(w1/3, 0.4/Ts, 250 rad/s)``, ``kp = 2 w_x``,
``kx = w_x (k_h0 + b kp)/kp`` (the 7.8 formula), ``ki = min(0.8 w_x, 40 rad/s) kx``. With an
exact feed-forward the loop bandwidth is no longer limited by w1/7: w1/3 is the highest that
stays well damped on the long flexible line; 0.4/Ts keeps w_x Ts <= 0.4 (at Ts = 2 ms,
w_x = 250 limit-cycles on the long-rigid and short-flexible lines). Other defaults:
v_branch = 1 mm/s, z_max = 400 N, tau = 6 ms, rest dead-band 50 kPa. Every lever can be switched off in
`EnhancedTuning`; with all of them off and the 7.8 gains this law is the paper's (within 1%).

The law runs on the compiled controller kernel as ``"enhanced"``: its per-sample arithmetic is
`soft_ecu.enhanced_law.enhanced_law` (its blocks of the packed arrays are documented there),
dispatched by ``soft_ecu.control_kernel.control_step`` like the paper's law, so the ECU node,
``ClutchController(law="enhanced")``, this module's `EnhancedController` and the batch closed
loop run the one function. Its tuning is `EnhancedTuning` (``law_params`` are its fields:
``clutch-bench sweep --set law.preview=3e-3``, ``law.flow_force=0``).
"""

from __future__ import annotations

from soft_ecu.controller import ClutchController
from soft_ecu.design_model import DesignModel
from soft_ecu.enhanced_law import (SIGNAL_NAMES, TS_PRODUCT, W1_DIVISOR, W_X_MAX, EnhancedSample, EnhancedTuning,
                                   enhanced_gains, tuning_from_params)
from soft_ecu.gains import Gains
from soft_ecu.reference import TR_DEFAULT
from soft_ecu.valve_inversion import DELTA_MIN, Q_EPS

__all__ = ["EnhancedController", "EnhancedSample", "EnhancedTuning", "enhanced_gains", "tuning_from_params",
           "SIGNAL_NAMES", "W1_DIVISOR", "TS_PRODUCT", "W_X_MAX"]


class EnhancedController(ClutchController):
    """``ClutchController(law="enhanced")`` with its tuning as an `EnhancedTuning`.

    Args:
        design: the ECU's plant model (uses also its `Cl` and `KB`).
        Ts: controller period [s].
        gains: overrides `tuning.gains` and the default `enhanced_gains(design, Ts)`.
        computation_delay: output each i_ref one sample later.
        tuning: `EnhancedTuning` (default: the documented design).
        delta_min, q_eps: valve inversion limits of docs/model.md 7.4.
        Tr: period of the reference rows passed to `step_at` [s].
    """

    def __init__(self, design: DesignModel, Ts: float, gains: Gains | None = None,
                 computation_delay: bool = False, *, tuning: EnhancedTuning | None = None,
                 delta_min: float = DELTA_MIN, q_eps: float = Q_EPS, Tr: float = TR_DEFAULT) -> None:
        if tuning is not None and not isinstance(tuning, EnhancedTuning):
            raise ValueError(f"`tuning` must be an EnhancedTuning or None, got {type(tuning).__name__}.")
        self.tuning = tuning or EnhancedTuning()
        super().__init__(design, Ts, gains if gains is not None else self.tuning.gains, computation_delay,
                         delta_min=delta_min, q_eps=q_eps, law="enhanced", law_params=self.tuning.params(), Tr=Tr)
