"""Reference generator (docs/model.md 7.1) and shift set-points (8.1)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from soft_ecu.reference import (
    JerkStage,
    ReferenceGenerator,
    ShiftProfile,
    ShiftReferenceStream,
    ZanasiFilter,
    generate_reference,
    jerk_length,
    shift_bounds,
    shift_reference,
)

TR = 1e-4
REL = 1e-9  # float tolerance on the bounds (observed: a few 1e-15)


def _check_bounds(T):
    prof = ShiftProfile(T)
    traj = shift_reference(prof, TR)
    vmax, amax, Tj = prof.bounds
    Tj_eff = jerk_length(Tj, TR) * TR
    x, v, a, j = traj.xvaj.T
    assert np.all(np.abs(v) <= vmax * (1 + REL))
    assert np.all(np.abs(a) <= amax * (1 + REL))
    assert np.all(np.abs(j) <= 2 * amax / Tj_eff * (1 + REL))
    # The filter tracks the final closing ramp (slope x_e/(0.1 T)) without lag and cannot
    # anticipate its end, so it overshoots below 0 by v^2/(2 amax) = 0.104 mm (at about 1.036 T).
    assert np.all(x >= -0.105e-3) and np.all(x <= prof.x_open * (1 + REL))
    # the bounds are actually used (the profile is bound-limited, not trivially inside)
    assert np.abs(v).max() > 0.95 * vmax and np.abs(a).max() > 0.95 * amax


@pytest.mark.parametrize("T", [0.25, 0.7, 1.3])
def test_reference_respects_bounds_benchmark_times(T):
    _check_bounds(T)


@settings(max_examples=12, deadline=None)
@given(st.floats(min_value=0.2, max_value=2.0))
def test_reference_respects_bounds_random_times(T):
    _check_bounds(T)


def test_bounds_table_of_8_1():
    vmax, amax, Tj = shift_bounds(0.25)
    assert vmax == pytest.approx(0.096) and amax == pytest.approx(7.68) and Tj == pytest.approx(7.5e-3)
    vmax, amax, Tj = shift_bounds(1.3)
    assert 2 * amax / Tj == pytest.approx(14.6, rel=5e-3)


# [V] timings of 8.1; tolerance 0.002*T (5 Tr at T = 0.25 s).
@pytest.mark.parametrize("T, t_open", [(0.25, 0.373), (0.55, 0.371), (0.7, 0.371), (1.3, 0.371), (2.0, 0.371)])
def test_reference_timings(T, t_open):
    traj = shift_reference(ShiftProfile(T), TR)
    x, t = traj.xvaj[:, 0], traj.t
    k_open = int(np.argmax(x >= 7.8e-3))
    assert (t[k_open] - 0.05) / T == pytest.approx(t_open, abs=0.002)
    k_closed = int(np.nonzero(x >= 0.2e-3)[0][-1]) + 1
    assert (t[k_closed] - 0.05) / T == pytest.approx(0.995, abs=0.002)
    assert np.count_nonzero(x > 4.25e-3) * TR / T == pytest.approx(0.529, abs=0.002)
    if T <= 1.3:  # the 0.15 s tail is too short for the slower filter at T = 2 s
        assert abs(x[-1]) < 1e-12  # back at rest at the end of the run


def test_moving_average_equivalence():
    """x*, v*, a* are exactly the moving averages over Tj of the filter's piecewise-polynomial output."""
    T = 0.25
    prof = ShiftProfile(T)
    t, r = prof.samples(TR)
    vmax, amax, Tj = prof.bounds
    N = jerk_length(Tj, TR)
    filt = ZanasiFilter(vmax, amax, TR, x0=r[0])
    xf, vf, af = np.array([filt.step(rk) for rk in r]).T
    traj = generate_reference(r, vmax, amax, Tj, TR)
    # per-step integrals of the filter output over [t_i, t_i+1] divided by Tr
    ix = xf + TR / 2 * vf + TR**2 / 6 * af
    iv = vf + TR / 2 * af
    pad = lambda arr, fill: np.concatenate([np.full(N, fill), arr])  # noqa: E731
    cx, cv, ca = (np.concatenate([[0.0], np.cumsum(pad(arr, fill))]) for arr, fill in ((ix, r[0]), (iv, 0.0), (af, 0.0)))
    k = np.arange(len(r))
    # window i = k-N .. k-1 -> padded indices k .. k+N-1
    mx, mv, ma = ((c[k + N] - c[k]) / N for c in (cx, cv, ca))
    np.testing.assert_allclose(traj[:, 0], mx, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj[:, 1], mv, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj[:, 2], ma, rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj[:, 3], (af - pad(af, 0.0)[: len(af)]) / (N * TR), rtol=0, atol=1e-9)


def test_per_step_and_batch_generators_agree():
    prof = ShiftProfile(0.7)
    t, r = prof.samples(TR)
    gen = ReferenceGenerator.for_shift_time(0.7, Tr=TR)
    per_step = np.array([gen.step(rk) for rk in r])
    np.testing.assert_allclose(per_step, shift_reference(prof, TR).xvaj, rtol=0, atol=1e-15)
    assert (gen.x, gen.v, gen.a, gen.j) == tuple(per_step[-1])


def test_filter_settles_on_a_step():
    gen = ReferenceGenerator(vmax=0.05, amax=2.0, Tj=0.01, x0=0.0)
    for _ in range(5000):
        out = gen.step(5e-3)
    assert out[0] == pytest.approx(5e-3, abs=1e-12)
    assert abs(out[1]) < 1e-12 and abs(out[2]) < 1e-9 and out[3] == 0.0


def test_jerk_stage_is_transparent_for_constant_acceleration():
    stage = JerkStage(10, TR, x0=1.0)
    for _ in range(10):
        stage.step(2.0)
    x, v, a, j = stage.step(2.0)
    assert a == pytest.approx(2.0) and j == 0.0


@pytest.mark.parametrize("bad", [0.0, -0.7, math.nan, math.inf])
def test_shift_time_validation(bad):
    with pytest.raises(ValueError, match="`T`"):
        ShiftProfile(bad)
    with pytest.raises(ValueError, match="`T`"):
        shift_bounds(bad)
    with pytest.raises(ValueError, match="`T`"):
        ReferenceGenerator.for_shift_time(bad)


def test_kind_validation():
    with pytest.raises(ValueError, match="`kind`"):
        ShiftProfile(0.7, kind="half")


def test_full_profile_shape():
    p = ShiftProfile(1.0)
    assert p.r(0.0) == 0.0 and p.r(0.05) == 8e-3 and p.r(0.05 + 0.449) == 8e-3
    assert p.r(0.05 + 0.45) == 4.5e-3 and p.r(0.05 + 0.69) == 4.5e-3
    assert p.r(0.05 + 0.80) == pytest.approx(2.75e-3)
    assert p.r(0.05 + 0.95) == pytest.approx(0.5e-3)
    assert p.r(0.05 + 1.0) == 0.0
    assert p.t_end == pytest.approx(0.05 + 1.0 + 0.15)


def test_open_and_close_are_the_halves_of_the_full_shift():
    T = 0.7
    full, opn, cls = ShiftProfile(T), ShiftProfile(T, "open"), ShiftProfile(T, "close")
    assert opn.bounds == full.bounds == cls.bounds
    assert cls.x_start == 8e-3 and opn.x_start == 0.0
    for t in np.linspace(0, full.t_end, 301):
        if t < 0.05 + 0.45 * T:
            assert opn.r(t) == full.r(t)
        if t >= 0.05:
            assert cls.r(t) == pytest.approx(full.r(t + 0.45 * T), abs=1e-15)
    # the references match too, since the filter has settled at x_open before the close command
    ref_full = shift_reference(full).xvaj
    ref_open = shift_reference(opn).xvaj
    ref_close = shift_reference(cls).xvaj
    n_open = int(round((0.05 + 0.45 * T) / TR))
    np.testing.assert_allclose(ref_open[:n_open], ref_full[:n_open], atol=1e-15)
    shift, k0 = int(round(0.45 * T / TR)), int(round(0.05 / TR))
    n = min(len(ref_close), len(ref_full) - shift)
    # equal up to the round-off left in the full shift's filter state (jerk chatter ~1e-6 m/s^3)
    for col, atol in enumerate((1e-12, 1e-12, 1e-9, 1e-5)):
        np.testing.assert_allclose(ref_close[k0:n, col], ref_full[k0 + shift:shift + n, col], rtol=0, atol=atol)


def test_close_never_opens_further():
    p = ShiftProfile(0.7, "close", x_start=3e-3)
    t, r = p.samples()
    assert r.max() == 3e-3 and r[-1] == 0.0
    x = shift_reference(p).xvaj[:, 0]
    assert x.max() <= 3e-3 + 1e-12


def test_trajectory_sampling_and_evaluation():
    traj = shift_reference(ShiftProfile(0.7))
    k = 2345
    assert traj.sample(k * TR) == tuple(traj.xvaj[k])
    assert traj.sample(k * TR + 0.5 * TR) == tuple(traj.xvaj[k])
    # the continuous evaluation hits the next sample exactly (exact integration with constant j*)
    x1 = traj.evaluate((k + 1) * TR - 1e-15)
    np.testing.assert_allclose(x1, traj.xvaj[k + 1], rtol=1e-6, atol=1e-9)
    assert traj.sample(1e3) == tuple(traj.xvaj[-1])


@pytest.mark.parametrize("Ts", [2e-4, 2e-3, 5e-3, 1e-2])
def test_stream_sampled_at_ts_equals_precomputed_reference(Ts):
    prof = ShiftProfile(0.25, "open")
    traj = shift_reference(prof)
    t_start = 1.234
    stream = ShiftReferenceStream(prof, t_start=t_start)
    assert stream.advance_to(t_start - 0.1) == (0.0, 0.0, 0.0, 0.0)
    k = 0
    while k * Ts <= traj.t[-1] + 1e-12:
        t = k * Ts
        assert stream.advance_to(t_start + t) == traj.sample(t)
        k += 1
    assert stream.advance_to(t_start + prof.t_end) == traj.sample(prof.t_end)
    assert stream.done


@pytest.mark.parametrize("kind", ["full", "open", "close"])
@pytest.mark.parametrize("T", [0.25, 0.7, 1.3, 2.0])
def test_vectorised_set_point_equals_the_scalar_one(kind, T):
    from soft_ecu.reference import ShiftProfile

    profile = ShiftProfile(T=T, kind=kind, x_start=None if kind != "close" else 6e-3)
    t, r = profile.samples()
    assert list(r) == [profile.r(tk) for tk in t]


@pytest.mark.parametrize("kind", ["full", "open", "close"])
def test_a_shift_time_off_by_rounding_steps_at_the_same_instants(kind):
    """The DBC's ShiftTime decodes 0.7 s as 700 * 0.001 = 0.7000000000000001 s: the boundary at
    0.45 T lands on a Tr instant either way, and both must step there (not one Tr later)."""
    wire = 700 * 0.001
    assert wire != 0.7
    t_plain, r_plain = ShiftProfile(0.7, kind, t0=0.0).samples()
    t_wire, r_wire = ShiftProfile(wire, kind, t0=0.0).samples()
    assert t_plain.size == t_wire.size
    assert np.allclose(r_plain, r_wire, rtol=1e-12, atol=1e-15)
    if kind == "full":
        k = 3150  # 0.45 * 0.7 s / 0.1 ms
        assert r_wire[k - 1] == 8e-3 and r_wire[k] == 4.5e-3 == r_plain[k]
    # the filter's bounds differ in the last bit, its sliding mode switches a few Tr apart: x* by < 2 um
    ref_plain = shift_reference(ShiftProfile(0.7, kind, t0=0.0)).xvaj
    ref_wire = shift_reference(ShiftProfile(wire, kind, t0=0.0)).xvaj
    assert np.max(np.abs(ref_plain[:, 0] - ref_wire[:, 0])) < 2e-6


def test_a_boundary_within_the_slack_counts_as_reached_and_one_beyond_it_does_not():
    from soft_ecu.reference import BOUNDARY_SLACK_S

    p = ShiftProfile(1.0, t0=0.0)
    assert p.r(0.45 - 0.5 * BOUNDARY_SLACK_S) == 4.5e-3
    assert p.r(0.45 - 2 * BOUNDARY_SLACK_S) == 8e-3
    assert p.r(-0.5 * BOUNDARY_SLACK_S) == 8e-3 and p.r(-2 * BOUNDARY_SLACK_S) == 0.0


@pytest.mark.parametrize("kind, T", [("full", 0.25), ("full", 1.3), ("open", 0.7), ("close", 0.4)])
def test_a_lazy_reference_makes_the_same_rows_as_read_and_none_beyond(kind, T):
    from soft_ecu.reference import LAZY_CHUNK_ROWS, ReferenceTrajectory

    profile = ShiftProfile(T, kind, t0=0.0, x_start=3e-3 if kind == "close" else 0.0)
    eager = shift_reference(profile, TR)
    lazy = ReferenceTrajectory.lazy(profile, float(eager.r[0]), TR)
    assert lazy._filled == 0 and lazy.t_last == eager.t[-1] and lazy.n == eager.t.size
    lazy.rows_through(10)
    assert lazy._filled == min(LAZY_CHUNK_ROWS, lazy.n)  # a chunk made, not the shift
    assert np.array_equal(lazy.t, eager.t)
    rng = np.random.default_rng(7)
    for k in sorted(rng.integers(0, len(eager.t), 12)):  # read here and there, forward, as the ECU does
        assert lazy.sample(k * TR) == eager.sample(k * TR)
    assert np.array_equal(lazy.xvaj, eager.xvaj) and np.array_equal(lazy.r, eager.r)  # bit for bit, whatever the chunks


def test_the_lazy_references_raw_samples_are_the_profiles_at_its_instants():
    """The lazy reference makes r_k at k * Tr, chunk by chunk; the profile's r_array at np.arange(n) * Tr."""
    from soft_ecu.reference import ReferenceTrajectory

    rng = np.random.default_rng(11)
    for _ in range(40):
        kind = ("full", "open", "close")[rng.integers(3)]
        profile = ShiftProfile(float(rng.uniform(0.05, 3.0)), kind, t0=float(rng.uniform(0, 0.1)),
                               x_start=float(rng.uniform(0, 9e-3)), tail=float(rng.uniform(0, 0.5)))
        lazy = ReferenceTrajectory.lazy(profile, 0.0, TR)
        assert np.array_equal(lazy.r, profile.r_array(lazy.t)), profile


def test_a_set_point_keeps_the_shape_of_its_times():
    profile = ShiftProfile(0.7, "full", t0=0.0)
    assert profile.r_array(np.float64(0.1)).shape == ()
    assert profile.r_array(np.zeros((2, 3))).shape == (2, 3)
    assert float(profile.r_array(0.1)) == profile.r(0.1) == 8e-3
