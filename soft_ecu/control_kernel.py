"""The compiled controller: one pure function per control sample on packed flat arrays.

Shaped like the plant's ``advance_kernel`` (and scipy's free ``rk_step`` beside the stateful
``OdeSolver.step``): :func:`pack` turns the ECU's design model, its gains and the options into
flat float64 arrays once, and :func:`control_step` runs docs/model.md 7.7 steps 1-10 for one sample,
including the valve inversion of 7.4, writing every logged signal into ``out`` and the
controller's memory into ``state``. The ECU node (through :class:`~soft_ecu.ecu_logic.ClutchEcu`),
:class:`~soft_ecu.controller.ClutchController` and the batch closed loop (``bench.closed_loop``)
call only this function, so the fast path and the tested path are one.

Calling convention::

    i_out = control_step(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out)

* ``ref``: float64[n, 4] rows (x*, v*, a*, j*) of the reference generator, one per Tr
  (``ReferenceTrajectory.xvaj``); ``k`` is the row of this sample, ``k_end`` the end of the rows
  the law may read ahead (a preview law clamps its look-ahead at ``k_end - 1``).
* ``x_m, p2_m, ps_m``: the measured clutch position [m], chamber and supply pressures [Pa].
* ``p, tab``: from :func:`pack`; ``state``, ``out``: from ``Packed.new_state/new_out``.
* returns the current to hold on the output until the next sample [A]; with the computation
  delay that is the previous sample's i_ref (the rest current at the first sample).

The packed layout (which index holds what) is in :mod:`soft_ecu.control_layout`.

The registered laws: ``paper`` (:func:`paper_law`, docs/model.md 7.7) and ``enhanced``
(``soft_ecu.enhanced_law.enhanced_law``, issue 14; its equations in ``soft_ecu.enhanced``).

How to add a law (``enhanced`` is the example to copy):

1. Give it an id in ``control_layout`` (``LAW_<NAME> = 2``) and write its per-sample function
   with the signature of :func:`paper_law` as ``@njit(cache=True)`` in its own module
   (``soft_ecu/<name>_law.py``), importing only ``control_layout``, ``clutch_physics``,
   ``gains`` and ``valve_inversion.invert_flow`` if it uses it (not this module: it imports the
   law). It must write out[O_X_REF .. O_SAT] and out[O_XV_REF] as the paper's law does, may
   write its own signals from out[O_LAW] on, keeps its memory from state[S_LAW] on and reads its
   parameters at p[int(p[P_LAW_OFF]) + j]. It returns i_ref; the delay is applied here.
2. Add one branch to :func:`control_step`: ``elif law == LAW_<NAME>: i_ref = <name>_law(...)``.
3. Register it at the end of this module: ``register_law(Law("<name>", LAW_<NAME>, "...",
   pack_law=..., n_state=..., signal_names=(...), design_gains=..., sample_type=..., lookahead_s=...))``
   (``lookahead_s(p)``: how far past row k it reads the reference, so that a lazily made
   reference has those rows: ``ReferenceTrajectory.rows_through``).
   ``pack_law(design, gains, options, tables)`` returns the law's own parameter vector from
   ``options.law_params`` (and may add tables through ``tables.add``, keeping the offsets in its
   parameters); ``design_gains(design, Ts, w_x=, kp=, kx=)`` gives the law's default gains. The
   name is then accepted everywhere a controller is chosen (``ClutchController(law=...)``,
   ``ClutchEcu(controller=...)``, scenarios, ``clutch-bench ecu/run/sweep --controller``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from numba import njit

from clutch_physics.tables import interp
from soft_ecu import control_layout as L
from soft_ecu import enhanced_law as EL
from soft_ecu.control_layout import LAW_ENHANCED, LAW_PAPER
from soft_ecu.design_model import DesignModel
from soft_ecu.gains import Gains, design_gains
from soft_ecu.reference import TR_DEFAULT
from soft_ecu.valve_inversion import DELTA_MIN, Q_EPS, TableBuilder, invert_flow, pack_inversion


@dataclass(frozen=True)
class ControlOptions:
    """How the law runs (everything that is neither the design model nor the gains).

    Attributes:
        Ts: sampling time [s].
        computation_delay: output each i_ref one sample later.
        delta_min, q_eps, p0: valve inversion parameters (docs/model.md 7.4).
        law: the controller's name in the registry (``law_names()``).
        law_params: the law's own tuning, read by its ``pack_law``.
        Tr: period of the reference rows handed to the step [s].
    """

    Ts: float
    computation_delay: bool = False
    delta_min: float = DELTA_MIN
    q_eps: float = Q_EPS
    p0: float = 0.0
    law: str = "paper"
    law_params: Mapping[str, Any] = field(default_factory=dict)
    Tr: float = TR_DEFAULT


@dataclass(frozen=True)
class Law:
    """A control law of the registry."""

    name: str
    law_id: int
    summary: str
    pack_law: Callable[[DesignModel, Gains, ControlOptions, TableBuilder], np.ndarray] | None = None
    n_state: int = 0
    signal_names: tuple[str, ...] = ()
    design_gains: Callable[..., Gains] = design_gains
    #: NamedTuple type of ``signals.snapshot()`` (None: one made from the signal names)
    sample_type: type | None = None
    #: the longest time past its sample's row the law reads the reference, from the packed ``p`` [s]
    lookahead_s: Callable[[np.ndarray], float] = lambda p: 0.0


LAWS: dict[str, Law] = {}


def register_law(law: Law) -> None:
    """Add a law to the registry (its branch in ``control_step`` must exist)."""
    LAWS[law.name] = law


def law_names() -> list[str]:
    """Names of the registered laws."""
    return list(LAWS)


def get_law(name: str) -> Law:
    """The registered law called ``name``.

    Raises:
        ValueError: unknown name; the message lists the known ones.
    """
    try:
        return LAWS[name]
    except (KeyError, TypeError):
        raise ValueError(f"controller: expected one of {law_names()}, got {name!r}") from None


class Packed:
    """The flat arrays of one controller (see ``control_layout``)."""

    __slots__ = ("p", "tab", "law", "n_state", "n_out")

    def __init__(self, p: np.ndarray, tab: np.ndarray, law: Law):
        self.p, self.tab, self.law = p, tab, law
        self.n_state = L.S_LAW + law.n_state
        self.n_out = L.O_LAW + len(law.signal_names)

    def new_state(self) -> np.ndarray:
        """The state at rest: the delayed output holds the rest current, the law's memory is 0."""
        st = np.zeros(self.n_state)
        st[L.S_PENDING] = self.p[L.P_I_REST]
        return st

    def new_out(self) -> np.ndarray:
        """The signals before the first sample: rest current out, spool at the dead-zone centre."""
        out = np.zeros(self.n_out)
        out[L.O_I_REF] = out[L.O_I_OUT] = self.p[L.P_I_REST]
        out[L.O_XV_REF] = self.p[L.P_XV_REST]
        return out


def pack(design: DesignModel, gains: Gains, options: ControlOptions) -> Packed:
    """Build the controller's flat arrays once.

    Raises:
        ValueError: unknown law, or a bad option or inversion parameter (named).
    """
    law = get_law(options.law)
    for name in ("Ts", "Tr"):
        val = getattr(options, name)
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val) or val <= 0:
            raise ValueError(f"`{name}` must be positive and finite, got {val!r}.")
    p = np.zeros(L.N_COMMON)
    tables = TableBuilder()
    p[L.P_LAW], p[L.P_TS], p[L.P_TR] = law.law_id, options.Ts, options.Tr
    p[L.P_DELAY] = 1.0 if options.computation_delay else 0.0
    p[L.P_M], p[L.P_A], p[L.P_B], p[L.P_V0] = design.m, design.A, design.b, design.V0
    p[L.P_INV_BETA], p[L.P_RL] = 1.0 / design.beta, design.Rl
    p[L.P_KX], p[L.P_KP] = gains.kx, gains.kp
    p[L.P_SMOOTH] = design.slope_smoothing
    p[L.P_FB_OFF], p[L.P_FB_N] = tables.add(design.fbar_x, design.fbar_y), len(design.fbar_x)
    p[L.P_FS_OFF] = tables.add(design.fbar_slope)
    pack_inversion(design, options.delta_min, options.q_eps, options.p0, p, tables)
    if law.pack_law is None and options.law_params:
        raise ValueError(f"controller {law.name!r} has no parameters of its own, got {sorted(options.law_params)}")
    extra = np.zeros(0) if law.pack_law is None else np.asarray(law.pack_law(design, gains, options, tables), float)
    p[L.P_LAW_OFF], p[L.P_LAW_N] = L.N_COMMON, extra.size
    return Packed(np.concatenate([p, extra]), tables.array(), law)


# --------------------------------------------------------------------------- compiled helpers
@njit(cache=True, inline="always")
def spring_force(p, tab, x):
    """f_bar(x) = (f0 + fc)/2 of the design model, clamped outside the table [N]."""
    return interp(tab, int(p[L.P_FB_OFF]), int(p[L.P_FB_N]), x)


@njit(cache=True, inline="always")
def spring_slope(p, tab, x):
    """df_bar/dx [N/m]: the segment slope (right-continuous, 0 outside the table), or the
    central difference over +-slope_smoothing when that is > 0 (``DesignModel.df_bar``)."""
    d = p[L.P_SMOOTH]
    off = int(p[L.P_FB_OFF])
    n = int(p[L.P_FB_N])
    if d > 0.0:
        return (interp(tab, off, n, x + d) - interp(tab, off, n, x - d)) / (2.0 * d)
    if x < tab[off] or x > tab[off + n - 1]:
        return 0.0
    j = 0
    while j < n - 2 and tab[off + j + 1] <= x:
        j += 1
    return tab[int(p[L.P_FS_OFF]) + j]


@njit(cache=True)
def paper_law(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out):
    """docs/model.md 7.7 steps 1-9 (eq. 12, the chamber inversion of 7.3, the valve inversion 7.4)."""
    x_ref = ref[k, L.R_X]
    v_ref = ref[k, L.R_V]
    a_ref = ref[k, L.R_A]
    j_ref = ref[k, L.R_J]
    A = p[L.P_A]
    m = p[L.P_M]
    b = p[L.P_B]
    x_tilde = x_m - x_ref
    p2_ref = (spring_force(p, tab, x_m) + b * v_ref + m * a_ref - p[L.P_KX] * x_tilde) / A
    p2_tilde = p2_m - p2_ref
    c = (p[L.P_V0] + A * x_m) * p[L.P_INV_BETA]  # Vc/beta
    xi = (spring_slope(p, tab, x_m) * v_ref + b * a_ref + m * j_ref) / A
    q_ref = A * v_ref - p[L.P_KP] * c * p2_tilde + c * xi
    p1_est = p2_m + p[L.P_RL] * q_ref
    i_ref, saturated, xv = invert_flow(q_ref, p1_est, ps_m, p, tab)
    out[L.O_X_REF] = x_ref
    out[L.O_V_REF] = v_ref
    out[L.O_A_REF] = a_ref
    out[L.O_J_REF] = j_ref
    out[L.O_X_TILDE] = x_tilde
    out[L.O_P2_REF] = p2_ref
    out[L.O_P2_TILDE] = p2_tilde
    out[L.O_XI] = xi
    out[L.O_Q_REF] = q_ref
    out[L.O_P1_EST] = p1_est
    out[L.O_SAT] = 1.0 if saturated else 0.0
    out[L.O_XV_REF] = xv
    return i_ref


@njit(cache=True)
def control_step(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out):
    """One control sample (docs/model.md 7.7 steps 1-10); returns the current to output now [A]."""
    law = int(p[L.P_LAW])
    if law == LAW_PAPER:
        i_ref = paper_law(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out)
    elif law == LAW_ENHANCED:
        i_ref = EL.enhanced_law(ref, k, k_end, x_m, p2_m, ps_m, p, tab, state, out)
    else:  # pack() admits registered laws only
        i_ref = math.nan
    if p[L.P_DELAY] != 0.0:
        i_out = state[L.S_PENDING]
        state[L.S_PENDING] = i_ref
    else:
        i_out = i_ref
    out[L.O_I_REF] = i_ref
    out[L.O_I_OUT] = i_out
    return i_out


register_law(Law("paper", LAW_PAPER, "the paper's backstepping controller (docs/model.md 7.2-7.4, gains of 7.8)"))
register_law(Law("enhanced", LAW_ENHANCED, "the enhanced controller of issue 14 (soft_ecu.enhanced)",
                 pack_law=EL.pack_enhanced, n_state=EL.N_STATE, signal_names=EL.SIGNAL_NAMES,
                 design_gains=EL.enhanced_gains, sample_type=EL.EnhancedSample, lookahead_s=EL.lookahead_s))
