"""The drive family (ramp, scurve, linkage) against its closed forms and four-bar theory (docs/drives.md)."""
import math
import pickle

import pytest

from wiper_model.drive import (
    DRIVE_CLASSES, RAMP_EDGE, REALISTIC_LINKAGE, DriveError, LinkageDrive, ParameterError, RampDrive, SCurveDrive,
    check_crank_rocker, make_drive,
)

V0 = 0.25
F_X = 92.72


def run(drive, command, t_end, dt=1e-3, probes_per_step=(0.0,)):
    """Step ``drive`` like the stepper: begin/at.../end per communication step; returns [(t, x, v, a)]."""
    out = []
    n = int(round(t_end / dt))
    for k in range(n):
        t0 = k * dt
        drive.begin(t0, command(t0))
        for frac in probes_per_step:
            t = t0 + frac * dt
            out.append((t, *drive.at(t)))
        drive.end(t0 + dt)
    return out


def R_ramp(tau, T):
    """Independent closed form: position after a unit change through the ramp (integral of clamp(tau/T))."""
    if tau <= 0:
        return 0.0
    return tau * tau / (2 * T) if tau < T else tau - T / 2


def square(stroke=1.0):
    return lambda t: V0 if math.floor(t / stroke + 1e-9) % 2 == 0 else -V0


# ---------------------------------------------------------------------------
# common interface
# ---------------------------------------------------------------------------

ALL = [RampDrive(0.1), SCurveDrive(0.1), LinkageDrive()]


@pytest.mark.parametrize("drive", ALL, ids=lambda d: d.name)
def test_rest_at_zero_before_the_first_begin_and_after_reset(drive):
    drive.reset()
    assert drive.at(0.0) == (0.0, 0.0, 0.0)
    assert drive.at(3.7) == (0.0, 0.0, 0.0)
    run(drive, square(), 0.3)
    assert drive.at(0.3) != (0.0, 0.0, 0.0)
    drive.reset()
    assert drive.at(0.3) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("drive", ALL, ids=lambda d: d.name)
def test_state_round_trip_replays_identically(drive):
    drive.reset()
    cmd = square(0.25)
    run(drive, cmd, 0.6)
    state = drive.get_state()
    assert isinstance(state, tuple) and all(type(v) is float for v in state)
    assert pickle.loads(pickle.dumps(state)) == state
    first = run_from(drive, cmd, 0.6, 1.2)
    drive.set_state(pickle.loads(pickle.dumps(state)))
    again = run_from(drive, cmd, 0.6, 1.2)
    assert first == again
    fresh = type(drive)(**params_of(drive))
    fresh.set_state(state)
    assert run_from(fresh, cmd, 0.6, 1.2) == first


def run_from(drive, command, t0, t1, dt=1e-3):
    out = []
    for k in range(int(round((t1 - t0) / dt))):
        t = t0 + k * dt
        drive.begin(t, command(t))
        out.append(drive.at(t + 0.37 * dt))
        drive.end(t + dt)
    return out


def params_of(drive):
    if isinstance(drive, LinkageDrive):
        return {k: getattr(drive, k) for k in ("crank", "coupler", "rocker", "ground", "arm", "motor_rpm", "v_nom")}
    return {"t_rev": drive.t_rev}


@pytest.mark.parametrize("drive", ALL, ids=lambda d: d.name)
def test_evaluation_does_not_mutate(drive):
    drive.reset()
    run(drive, square(0.05), 0.1)
    drive.begin(0.1, -V0)
    before = drive.get_state()
    ref = drive.at(0.1004)
    for k in range(1000):   # event location probes fractional times, in any order
        drive.at(0.1 + ((k * 7919) % 1000) * 1e-6)
    assert drive.get_state() == before
    assert drive.at(0.1004) == ref


@pytest.mark.parametrize("drive", ALL, ids=lambda d: d.name)
def test_bad_runtime_inputs_raise_with_exact_messages(drive):
    drive.reset()
    drive.begin(0.5, V0)
    with pytest.raises(DriveError, match=r"^v_cmd = nan is not allowed: must be a finite number$"):
        drive.begin(0.6, math.nan)
    with pytest.raises(DriveError, match=r"^v_cmd = '0.25' is not allowed: must be a finite number$"):
        drive.begin(0.6, "0.25")
    with pytest.raises(DriveError, match=r"^t = inf is not allowed: must be a finite number$"):
        drive.end(math.inf)
    with pytest.raises(DriveError, match=rf"^t = 0.4 is not allowed: the {drive.name} drive's last step began at 0.5 s "
                                         r"\(restore an earlier state with set_state\(\) to step back\)$"):
        drive.begin(0.4, V0)
    with pytest.raises(DriveError, match=rf"^{drive.name} drive state \(1.0, 2.0\) is not allowed: must be a tuple from get_state\(\)$"):
        drive.set_state((1.0, 2.0))
    with pytest.raises(DriveError, match=r"is not allowed: must be a tuple from get_state\(\)$"):
        drive.set_state(None)


@pytest.mark.parametrize("cls", [RampDrive, SCurveDrive], ids=lambda c: c.name)
@pytest.mark.parametrize("bad, shown", [(0.0, "0.0"), (-0.1, "-0.1"), (10.5, "10.5"), (math.nan, "nan"),
                                        (math.inf, "inf"), ("0.1", "'0.1'"), (True, "True"), (None, "None")])
def test_t_rev_out_of_range_is_refused(cls, bad, shown):
    with pytest.raises(ParameterError, match=rf"^t_rev_s \(drive.t_rev\) = {re_escape(shown)} is not allowed: "
                                             r"must be a finite number >= 0.001 and <= 2$"):
        cls(bad)


def re_escape(s):
    import re
    return re.escape(s)


@pytest.mark.parametrize("field, param", [("crank", "crank_m"), ("coupler", "coupler_m"), ("rocker", "rocker_m"),
                                          ("ground", "ground_m"), ("arm", "arm_m"), ("motor_rpm", "motor_rpm"),
                                          ("v_nom", "v_nom")])
def test_linkage_parameters_out_of_range_are_refused(field, param):
    # the drive checks with the one parameter table (WiperParameters' field names in the message)
    with pytest.raises(ParameterError, match=rf"^{param} \(drive.{field}\) = -1.0 is not allowed: must be a finite number >= "):
        LinkageDrive(**{field: -1.0})
    with pytest.raises(ParameterError, match=rf"^{param} \(drive.{field}\) = nan is not allowed"):
        LinkageDrive(**{field: math.nan})


def test_make_drive_by_name():
    assert isinstance(make_drive("ramp", t_rev=0.2), RampDrive)
    assert make_drive("scurve", t_rev=0.2).t_rev == 0.2
    assert isinstance(make_drive("linkage"), LinkageDrive)
    assert set(DRIVE_CLASSES) == {"ramp", "scurve", "linkage"}
    with pytest.raises(ParameterError, match=r"^drive model = 'servo' is not allowed: must be one of 'ramp', 'scurve', "
                                             r"'linkage' \(ideal and servo are built into the stepper\)$"):
        make_drive("servo")


# ---------------------------------------------------------------------------
# ramp
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("T", [0.002, 0.0107, 0.1, 0.5])
def test_ramp_reversal_is_linear_over_exactly_t_rev(T):
    d = RampDrive(T)
    dt = 1e-3
    probes = [i / 7 for i in range(7)]
    rows = run(d, square(1.0), 1.0 + T + 0.05, dt, probes)
    worst = 0.0
    for t, x, v, a in rows:
        x_ref = V0 * R_ramp(t, T) - 2 * V0 * R_ramp(t - 1.0, T)
        v_ref = V0 * min(max(t / T, 0), 1) - 2 * V0 * min(max((t - 1.0) / T, 0), 1)
        # the acceleration steps to 0 at the ramp's end; within RAMP_EDGE of t_rev before it counts as after
        T_in = T * (1.0 - RAMP_EDGE)
        a_ref = (V0 / T if 0 <= t < T_in else 0.0) + (-2 * V0 / T if 1.0 <= t and t - 1.0 < T_in else 0.0)
        worst = max(worst, abs(x - x_ref), abs(v - v_ref), abs(a - a_ref) * T)
    assert worst < 1e-12
    # the reversal: +V0 at t = 1, -V0 exactly t_rev later, constant acceleration -2 V0 / t_rev between
    d2 = RampDrive(T)
    d2.begin(0.0, V0)
    d2.end(1.0)
    d2.begin(1.0, -V0)
    assert d2.at(1.0)[1] == pytest.approx(V0, abs=1e-15)
    assert d2.at(1.0 + T * (1 + 1e-12))[1:] == pytest.approx((-V0, 0.0), abs=1e-15)
    assert d2.at(1.0 + T * (1 - 1e-8))[2] == pytest.approx(-2 * V0 / T, rel=1e-14)
    assert d2.at(1.0 + T * (1 - 0.5 * RAMP_EDGE))[2] == 0.0  # within round-off of the end: after it
    assert d2.at(1.0 + 0.999 * T)[2] == pytest.approx(-2 * V0 / T, rel=1e-14)
    assert d2.reversal_time() == T


def test_ramp_is_the_moving_average_of_the_command():
    """The definition itself: v_B(t) = (1/T) * integral over [t - T, t] of the staircase command."""
    T, dt = 0.013, 1e-3
    levels = [0.0, 0.25, 0.1, -0.2, -0.25, 0.05, 0.3, 0.3, -0.1]
    cmd = lambda t: levels[min(int(t / (3 * dt) + 1e-9), len(levels) - 1)]
    d = RampDrive(T)
    rows = run(d, cmd, 0.027, dt, [0.0, 0.31, 0.77])
    for t, _x, v, _a in rows:
        # exact integral of the piecewise-constant command (changes at multiples of 3 dt)
        lo, hi, acc = max(t - T, 0.0), t, 0.0
        edges = sorted({lo, hi, *[k * 3 * dt for k in range(12) if lo < k * 3 * dt < hi]})
        for e0, e1 in zip(edges, edges[1:]):
            acc += cmd(0.5 * (e0 + e1)) * (e1 - e0)
        assert v == pytest.approx(acc / T, abs=1e-13)


def zv(f_hz):
    """Undamped ZV shaper: amplitudes and times (s)."""
    return (0.5, 0.5), (0.0, 0.5 / f_hz)


@pytest.mark.parametrize("T", [0.004, 0.1])
def test_ramp_of_a_shaped_staircase_is_the_superposition_and_commutes_with_the_shaper(T):
    amps, times = zv(F_X)
    dt = 1e-4
    t_rev_cmd = 0.05

    def unshaped(t):
        return V0 if t < t_rev_cmd - 1e-12 else -V0

    def shaped(t):    # the shaper applied to the command, impulses off the step grid
        return sum(A * (0.0 if t < tj - 1e-12 else unshaped(t - tj)) for A, tj in zip(amps, times))

    # command changes of the shaped staircase as held on the 1e-4 s grid
    d = RampDrive(T)
    rows = run(d, shaped, 0.2, dt, [0.0, 0.5])
    changes, prev = [], 0.0
    for k in range(2000):
        v = shaped(k * dt)
        if v != prev:
            changes.append((k * dt, v - prev))
            prev = v
    assert len(changes) == 4   # 0 -> V0/2 -> V0, then the reversal in two halves
    for t, x, v, a in rows:
        x_ref = sum(D * R_ramp(t - ti, T) for ti, D in changes)
        v_ref = sum(D * min(max((t - ti) / T, 0.0), 1.0) for ti, D in changes)
        assert x == pytest.approx(x_ref, abs=1e-12)
        assert v == pytest.approx(v_ref, abs=1e-12)
    # linearity: ramp(shaped) = sum_j A_j ramp(unshaped)(t - t_j) with the same grid rounding
    grid_times = [math.ceil(tj / dt - 1e-9) * dt for tj in times]
    base = RampDrive(T)
    base_rows = {round(t, 9): (x, v) for t, x, v, _ in run(base, unshaped, 0.2, dt, [0.0])}
    for t, x, v, _ in rows[::2]:
        xs = vs = 0.0
        for A, tg in zip(amps, grid_times):
            key = round(t - tg, 9)
            if key >= 0:
                xs += A * base_rows[key][0]
                vs += A * base_rows[key][1]
        assert x == pytest.approx(xs, abs=1e-12) and v == pytest.approx(vs, abs=1e-12)


def test_ramp_long_run_folds_without_drift():
    T = 0.1
    d = RampDrive(T)
    rows = run(d, square(1.0), 20.0, 1e-3)
    t, x, v, _ = rows[-1]
    x_ref = V0 * R_ramp(t, T) + sum(-2 * V0 * (-1) ** (k + 1) * R_ramp(t - k, T) for k in range(1, 20))
    assert x == pytest.approx(x_ref, abs=1e-12)
    assert len(d.get_state()) == 6   # every finished change folded


def test_ramp_transfer_is_sinc_with_zeros_at_multiples_of_one_over_t_rev():
    d = RampDrive(0.1)
    for k in (1, 2, 5, 9):
        assert d.transfer_abs(k / 0.1) < 1e-15
    assert d.transfer_abs(0.0) == 1.0
    # |H| from the impulse response (1/T on [0, T]) by quadrature
    for f in (3.3, 85.0, 92.72, 128.2):
        n = 20000
        re = sum(math.cos(2 * math.pi * f * (i + 0.5) * 0.1 / n) for i in range(n)) / n
        im = sum(math.sin(2 * math.pi * f * (i + 0.5) * 0.1 / n) for i in range(n)) / n
        assert d.transfer_abs(f) == pytest.approx(math.hypot(re, im), abs=1e-6)


# ---------------------------------------------------------------------------
# scurve
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("T", [0.004, 0.1, 0.5])
def test_scurve_reversal_takes_t_rev_with_continuous_acceleration_and_bounded_jerk(T):
    d = SCurveDrive(T)
    d.begin(0.0, V0)
    d.end(2.0)
    d.begin(2.0, -V0)
    delta = -2 * V0
    # total time exactly t_rev
    assert d.at(2.0)[1] == pytest.approx(V0, abs=1e-15)
    assert d.at(2.0 + T * (1 + 1e-12))[1:] == pytest.approx((-V0, 0.0), abs=1e-14)
    assert d.at(2.0 + 0.999 * T)[1] > -V0 + 1e-9
    # acceleration: a triangle peaking at 2 delta / t_rev halfway
    assert d.at(2.0 + T / 2)[2] == pytest.approx(2 * delta / T, rel=1e-12)
    n = 4000
    h = T / n
    prev = d.at(2.0 - h)[2]
    jmax = 0.0
    for i in range(n + 2):
        a = d.at(2.0 + i * h)[2]
        jmax = max(jmax, abs(a - prev) / h)
        prev = a
    bound = d.jerk_bound(delta)
    assert bound == pytest.approx(4 * 2 * V0 / T ** 2)
    assert jmax <= bound * (1 + 1e-9)       # no jumps: a jump would show as |delta a|/h >> bound
    assert jmax > 0.99 * bound
    # position is the integral of velocity (central differences) and of the unit response
    for frac in (0.1, 0.3, 0.5, 0.77, 0.99, 1.3):
        t = 2.0 + frac * T
        e = 1e-7 * T
        x1, x0 = d.at(t + e)[0], d.at(t - e)[0]
        assert (x1 - x0) / (2 * e) == pytest.approx(d.at(t)[1], abs=1e-7)
        S0 = SCurveDrive.unit_response(t, T)[0]
        S1 = SCurveDrive.unit_response(t - 2.0, T)[0]
        assert d.at(t)[0] == pytest.approx(V0 * S0 + delta * S1, abs=1e-13)


def test_scurve_is_two_cascaded_half_width_ramps():
    T = 0.02
    s, r = SCurveDrive(T), RampDrive(T / 2)
    for dr in (s, r):
        dr.begin(0.0, V0)
    # s(t) = (2/T) * integral over [t - T/2, t] of the half-width ramp's velocity (piecewise linear: Simpson is exact per piece)
    for t in (0.001, 0.004, 0.0099, 0.0101, 0.013, 0.0199, 0.025):
        lo = max(t - T / 2, 0.0)
        pts = sorted({lo, t, *[p for p in (T / 2,) if lo < p < t]})
        acc = 0.0
        for p0, p1 in zip(pts, pts[1:]):
            acc += (p1 - p0) / 6 * (r.at(p0)[1] + 4 * r.at(0.5 * (p0 + p1))[1] + r.at(p1)[1])
        assert s.at(t)[1] == pytest.approx(acc / (T / 2), abs=1e-14)


def test_scurve_transfer_is_sinc_squared():
    d = SCurveDrive(0.1)
    assert d.transfer_abs(20.0) < 1e-30 and d.transfer_abs(40.0) < 1e-30
    assert d.transfer_abs(10.0) == pytest.approx((2 / math.pi) ** 2)
    assert d.reversal_time() == 0.1


# ---------------------------------------------------------------------------
# linkage
# ---------------------------------------------------------------------------

def freudenstein_theta4(a, b, c, d, th2):
    """Independent position solution (Freudenstein / Norton, open branch): rocker angle for crank angle th2."""
    K1, K2, K3 = d / a, d / c, (a * a - b * b + c * c + d * d) / (2 * a * c)
    A = math.cos(th2) - K1 - K2 * math.cos(th2) + K3
    B = -2 * math.sin(th2)
    C = K1 - (K2 + 1) * math.cos(th2) + K3
    return 2 * math.atan2(-B - math.sqrt(B * B - 4 * A * C), 2 * A)


NONCENTRIC = {"crank": 0.035, "coupler": 0.23, "rocker": 0.07, "ground": 0.24}


@pytest.mark.parametrize("links", [None, NONCENTRIC], ids=["realistic", "noncentric"])
def test_linkage_position_matches_the_freudenstein_solution(links):
    L = LinkageDrive(**(links or {}))
    a, b, c, d = L.crank, L.coupler, L.rocker, L.ground
    th2_0 = L.dead_points()["theta2_extended"]
    t4_0 = freudenstein_theta4(a, b, c, d, th2_0)
    for i in range(73):
        th2 = th2_0 + 2 * math.pi * i / 72
        dth = (freudenstein_theta4(a, b, c, d, th2) - t4_0 + math.pi) % (2 * math.pi) - math.pi
        x = L.kinematics(th2)[0]
        assert abs(x) == pytest.approx(L.arm * abs(dth), abs=1e-12)
        assert x >= -1e-12


@pytest.mark.parametrize("links", [None, NONCENTRIC], ids=["realistic", "noncentric"])
def test_linkage_velocity_and_acceleration_are_the_derivatives_of_the_position(links):
    L = LinkageDrive(**(links or {}))
    L.begin(0.0, V0)
    period = 60.0 / L.motor_rpm
    h = 1e-5
    for i in range(50):
        t = period * (i + 0.31) / 50
        x, v, a = L.at(t)
        xp, vp, _ = L.at(t + h)
        xm, vm, _ = L.at(t - h)
        assert (xp - xm) / (2 * h) == pytest.approx(v, abs=1e-8 * max(1.0, abs(v)))
        assert (vp - vm) / (2 * h) == pytest.approx(a, abs=1e-6 * max(1.0, abs(a)))


@pytest.mark.parametrize("links", [None, NONCENTRIC], ids=["realistic", "noncentric"])
def test_linkage_dead_points_swing_and_time_ratio_match_four_bar_theory(links):
    L = LinkageDrive(**(links or {}))
    a, b, c, d = L.crank, L.coupler, L.rocker, L.ground
    # rocker extremes from the triangle O2-O4-B with O2B = b + a (extended) and b - a (folded)
    psi = (math.acos((c * c + d * d - (b + a) ** 2) / (2 * c * d))
           - math.acos((c * c + d * d - (b - a) ** 2) / (2 * c * d)))
    alpha = (math.acos(((b - a) ** 2 + d * d - c * c) / (2 * (b - a) * d))
             - math.acos(((b + a) ** 2 + d * d - c * c) / (2 * (b + a) * d)))
    assert L.swing_angle() == pytest.approx(psi, rel=1e-12)
    q = L.time_ratio()
    assert q == pytest.approx((math.pi + alpha) / (math.pi - alpha), rel=1e-12) or \
        q == pytest.approx((math.pi - alpha) / (math.pi + alpha), rel=1e-12)
    if links is None:   # centric: crank^2 + ground^2 = coupler^2 + rocker^2
        assert L.swing_angle() == pytest.approx(2 * math.asin(a / c), rel=1e-12)
        assert q == pytest.approx(1.0, abs=1e-12)
    # the blade point: x_B = 0 and v_B = 0 at the start, arm*swing and v_B = 0 at the other dead point
    t1, t2 = L.stroke_times()
    L.begin(0.0, V0)
    assert L.at(0.0)[:2] == pytest.approx((0.0, 0.0), abs=1e-12)
    x1, v1, a1 = L.at(t1)
    assert x1 == pytest.approx(L.arm * psi, rel=1e-12) and v1 == pytest.approx(0.0, abs=1e-12)
    assert a1 < 0 < L.at(0.0)[2]
    assert L.at(t1 + t2)[:2] == pytest.approx((0.0, 0.0), abs=1e-10)
    assert max(L.at(t1 * k / 200)[0] for k in range(201)) == pytest.approx(L.arm * psi, rel=1e-9)
    lo, hi = L.transmission_angles()
    assert 0 < lo < math.pi / 2 < hi < math.pi


def test_linkage_stroke_period_follows_the_motor_speed_and_the_command_magnitude():
    L = LinkageDrive()                       # 45 rpm at |v_cmd| = 0.25 m/s
    assert L.stroke_times() == pytest.approx((60 / 45 / 2, 60 / 45 / 2), rel=1e-12)
    assert L.stroke_times(0.125) == pytest.approx((60 / 45, 60 / 45), rel=1e-12)
    cycle = 60.0 / 45.0
    L.begin(0.0, V0)
    assert L.at(cycle)[0] == pytest.approx(0.0, abs=1e-12)
    assert L.at(cycle / 2)[1] == pytest.approx(0.0, abs=1e-12)
    # the sign of the command is not used (the motor turns one way), its magnitude is
    M = LinkageDrive()
    M.begin(0.0, -V0)
    assert M.at(0.37) == L.at(0.37)
    H = LinkageDrive()
    H.begin(0.0, V0 / 2)
    assert H.at(0.74)[0] == pytest.approx(L.at(0.37)[0], abs=1e-15)
    assert H.at(0.74)[1] == pytest.approx(L.at(0.37)[1] / 2, abs=1e-15)
    # a zero command stops the crank where it is
    L.end(0.2)
    L.begin(0.2, 0.0)
    assert L.at(0.5) == (pytest.approx(L.at(0.2)[0], abs=0), 0.0, 0.0)


def test_matched_linkage_reverses_on_the_square_commands_reversal_times():
    L = LinkageDrive.matched(v0=V0, stroke_s=1.0)
    assert L.motor_rpm == 30.0
    assert L.arm * L.swing_angle() == pytest.approx(V0 * 1.0)
    rows = run(L, square(1.0), 4.0, 1e-3)
    for k in (1, 2, 3):
        t, x, v, a = rows[k * 1000]
        assert v == pytest.approx(0.0, abs=1e-12)
        assert x == pytest.approx(V0 if k % 2 else 0.0, abs=1e-12)
    assert 0.2 < L.reversal_time() < 1.0


@pytest.mark.parametrize("links, pattern", [
    ({"crank": 0.1, "coupler": 0.1, "rocker": 0.1, "ground": 0.35},
     r"^linkage crank = 0.1, coupler = 0.1, rocker = 0.1, ground = 0.35 m is not allowed: not a Grashof linkage, "
     r"shortest \+ longest = 0.45 m must be < the sum of the other two = 0.2 m \(no link can turn fully\)$"),
    ({"crank": 0.04, "coupler": 0.25, "rocker": 0.06, "ground": 0.27},
     r"^linkage crank = 0.04, coupler = 0.25, rocker = 0.06, ground = 0.27 m is not allowed: not a Grashof linkage, "
     r"shortest \+ longest = 0.31 m must be < the sum of the other two = 0.31 m \(no link can turn fully\)$"),
    ({"crank": 0.06, "coupler": 0.246, "rocker": 0.04, "ground": 0.25},
     r"^linkage crank = 0.06, coupler = 0.246, rocker = 0.04, ground = 0.25 m is not allowed: a crank-rocker needs "
     r"the crank strictly the shortest link, here the rocker = 0.04 m is shorter \(a rocker-crank: the motor would rock\)$"),
    ({"crank": 0.05, "coupler": 0.2, "rocker": 0.05, "ground": 0.2},   # a tie for the shortest is never Grashof
     r"^linkage crank = 0.05, coupler = 0.2, rocker = 0.05, ground = 0.2 m is not allowed: not a Grashof linkage, "
     r"shortest \+ longest = 0.25 m must be < the sum of the other two = 0.25 m \(no link can turn fully\)$"),
    ({"crank": 0.05, "coupler": 0.07, "rocker": 0.06, "ground": 0.03},
     r"^linkage crank = 0.05, coupler = 0.07, rocker = 0.06, ground = 0.03 m is not allowed: a crank-rocker needs "
     r"the crank strictly the shortest link, here the ground = 0.03 m is shorter \(a double-crank\)$"),
])
def test_link_sets_that_are_not_a_crank_rocker_are_refused_naming_the_lengths(links, pattern):
    with pytest.raises(ParameterError, match=pattern):
        check_crank_rocker(**links)
    with pytest.raises(ParameterError, match=pattern):
        LinkageDrive(**links)


def test_realistic_linkage_is_a_centric_crank_rocker_with_plausible_numbers():
    L = LinkageDrive(**REALISTIC_LINKAGE)
    assert math.degrees(L.swing_angle()) == pytest.approx(83.62, abs=0.01)
    lo, hi = (math.degrees(x) for x in L.transmission_angles())
    assert lo > 40 and hi < 140                 # the usual design rule
    assert 0.2 < L.reversal_time() < 0.5        # seconds: far slower than the 10.8 ms mode period


def test_zv_shaped_command_pauses_the_matched_linkage_and_later_pauses_drift_off_the_dead_points():
    """docs/drives.md: each ZV pause (T_d/2 = 5.39 ms) puts the crank behind the command's timeline."""
    L = LinkageDrive.matched()
    half = 0.5 / F_X
    dt = 1e-4

    def cmd(t):
        k = math.floor(t + 1e-9)
        return 0.0 if k >= 1 and t - k < half - 1e-12 else (V0 if k % 2 == 0 else -V0)

    jumps = {}
    for i in range(int(round(2.01 / dt))):
        t = i * dt
        before = L.at(t)
        L.begin(t, cmd(t))
        after = L.at(t)
        if after[1] != before[1] or after[2] != before[2]:
            jumps.setdefault(round(t), []).append((before, after))
        L.end(t + dt)
    (b1, a1), _ = jumps[1]
    assert abs(b1[1]) < 1e-12 and a1[1] == 0.0 and a1[2] == 0.0 and b1[2] != 0.0   # pause on the dead point
    (b2, a2), _ = jumps[2]
    assert abs(b2[1]) == pytest.approx(9.5e-3, rel=0.02) and a2[1] == 0.0          # 5.39 ms early: v_B jumps
