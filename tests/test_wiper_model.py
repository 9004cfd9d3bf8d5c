"""Wiper core: modal analysis, equilibrium, hybrid behaviour, state, stepping invariants."""
import math

import numpy as np
import pytest

from wiper_model import (
    FLIGHT, FLIP, SLIP, STICK, WiperParameters, WiperStepper, modal_analysis, simulate, square_command,
)
from wiper_model.model import coeffs, equilibrium


def _ring(params, dx=0.0, dy=0.0, t_end=4.0, dt=1e-4):
    """Free vibration from equilibrium + an initial offset, lip stuck, base at rest."""
    st = WiperStepper(params)
    state = list(st.get_state())
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, phi = state[1]
    state[1] = (x + dx, vx, y + dy, vy, xE, vE, xB, vB, aB, ax, ay, aE, phi)
    st.set_state(tuple(state))
    st.step(0.0, 1e-9, 0.0)  # refresh accelerations at the displaced state
    n = int(round(t_end / dt))
    xs, ys, modes = np.empty(n), np.empty(n), np.empty(n, dtype=int)
    for i in range(n):
        st.step(i * dt, dt, 0.0)
        o = st.outputs()
        xs[i], ys[i], modes[i] = o["blade.x"], o["blade.y"], o["contact.mode"]
    return xs, ys, modes, dt


def _peak_hz(sig, dt):
    sig = (sig - sig.mean()) * np.hanning(sig.size)
    spec = np.abs(np.fft.rfft(sig))
    k = int(np.argmax(spec[1:])) + 1
    a, b, c = np.log(spec[k - 1 : k + 2])
    frac = 0.5 * (a - c) / (a - 2 * b + c)  # parabolic interpolation on the log spectrum
    return (k + frac) / (sig.size * dt), 1.0 / (sig.size * dt)


def test_tuned_stiffness_matches_model_md_and_stick_frequencies():
    p = WiperParameters()
    assert p.k_x == pytest.approx(65086, abs=1.0)
    assert p.k_n == pytest.approx(125537, abs=1.0)
    assert p.k_t == pytest.approx(5000.0) and p.k_a == pytest.approx(0.64)
    m = modal_analysis(p, "stick")
    assert m.f_undamped_hz[0] == pytest.approx(92.72, abs=0.01)
    assert m.f_undamped_hz[1] == pytest.approx(128.2, abs=0.01)
    assert m.x_mode == 0 and not m.flutter


@pytest.mark.parametrize("f_x, f_y, theta_h", [(80.0, 150.0, 10.0), (92.72, 128.2, 15.0), (60.0, 90.0, 5.0)])
def test_stick_frequencies_follow_other_targets(f_x, f_y, theta_h):
    p = WiperParameters(f_stick_x_hz=f_x, f_stick_y_hz=f_y, theta_H_deg=theta_h)
    f = modal_analysis(p, "stick").f_undamped_hz
    assert f == pytest.approx((f_x, f_y), abs=0.01)


def test_slip_modes_move_and_depend_on_direction():
    p = WiperParameters()
    plus, minus = modal_analysis(p, "slip", +1), modal_analysis(p, "slip", -1)
    # MODEL.md: in slip the modes move to about 85-94 Hz and 124-131 Hz
    assert 84 < minus.f_undamped_hz[0] < plus.f_undamped_hz[0] < 95
    assert 124 < plus.f_undamped_hz[1] < minus.f_undamped_hz[1] < 132
    assert not plus.flutter and not minus.flutter


def test_flutter_is_flagged_when_friction_coupling_makes_eigenvalues_complex():
    # high friction and close modes: the non-symmetric K_xy = k_x t - s mu k_n coalesces the modes
    p = WiperParameters(mu_k=1.0, mu_s=1.21, f_stick_x_hz=90.0, f_stick_y_hz=130.0)
    assert modal_analysis(p, "slip", +1).flutter
    assert not modal_analysis(p, "slip", -1).flutter
    assert not modal_analysis(p, "stick").flutter


def test_free_vibration_with_lip_stuck_rings_at_stick_frequencies():
    p = WiperParameters()
    xs, _, modes, dt = _ring(p, dx=2e-6)
    assert np.all(modes == STICK)
    f, res = _peak_hz(xs, dt)
    assert abs(f - 92.72) < res
    _, ys, modes, dt = _ring(p, dy=-2e-6)
    assert np.all(modes == STICK)
    f, res = _peak_hz(ys, dt)
    assert abs(f - 128.2) < res


def test_static_equilibrium_at_rest():
    p = WiperParameters()
    c = coeffs(p)
    st = WiperStepper(p)
    o0 = st.outputs()
    # N = F_y0 - F_x0 tan(theta_H) (k_y = 0): the normal preload implied by eqs. 9-10
    assert o0["contact.N"] == pytest.approx(p.F_y0 - p.F_x0 * p.tan_h, rel=1e-12)
    assert o0["contact.N"] == pytest.approx(9.3257, abs=1e-3)
    assert o0["blade.ax"] == pytest.approx(0.0, abs=1e-9) and o0["blade.ay"] == pytest.approx(0.0, abs=1e-9)
    for i in range(1000):
        st.step(i * 1e-3, 1e-3, 0.0)
    o1 = st.outputs()
    for k in ("blade.x", "blade.y", "contact.N", "contact.P"):
        assert o1[k] == pytest.approx(o0[k], abs=1e-12)
    assert o1["contact.mode"] == STICK and o1["contact.n_slip"] == 0
    x, y, N, xE, phi = equilibrium(c)
    assert (N, xE, phi) == (pytest.approx(o0["contact.N"], rel=1e-12), x, 0.0)
    assert (x, y) == pytest.approx((o0["blade.x"], o0["blade.y"]), abs=1e-15)


def test_equilibrium_with_glass_slope_and_arm_spring():
    p = WiperParameters(theta_G=0.1, k_y=2000.0, c_y=1.0)
    st = WiperStepper(p)
    for i in range(500):
        st.step(i * 1e-3, 1e-3, 0.0)
    o = st.outputs()
    assert abs(o["blade.vx"]) < 1e-12 and abs(o["blade.vy"]) < 1e-12
    # every force is the gradient of its potential (x-components on the sloped glass included):
    # e = -(F_x0 + theta_G F_y0)/k_x, N = k_n (F_y0 + k_x e tan(theta_H))/(k_n + k_y)
    e = -(p.F_x0 + p.theta_G * p.F_y0) / p.k_x
    assert o["contact.N"] == pytest.approx(p.k_n * (p.F_y0 + p.k_x * e * p.tan_h) / (p.k_n + p.k_y), rel=1e-9)
    assert o["arm.deflection"] == pytest.approx(e, rel=1e-9)


@pytest.fixture(scope="module")
def nominal_run():
    return simulate(WiperParameters(), square_command, 20.0, 1e-3)


#: The rigid lip's flip under the servo drive (the defaults of contact physics v2 before the calibration).
FLIP_SERVO = {"drive_model": "servo", "lip_model": "rigid_flip"}


@pytest.fixture(scope="module")
def flip_run():
    return simulate(WiperParameters(**FLIP_SERVO), square_command, 20.0, 1e-3)


def test_flip_run_flips_the_lip_once_per_reversal_and_does_not_jump(flip_run):
    r = flip_run
    for v in r.outputs.values():
        assert np.all(np.isfinite(v))
    mode = r["contact.mode"]
    assert not np.any(mode == FLIGHT)
    # 19 reversals: the lip leaves its stop and flips through upright once per reversal
    flips = np.flatnonzero((mode[1:] == FLIP) & (mode[:-1] != FLIP)) + 1
    assert flips.size == 19
    t_flip = r.time[flips]
    reversal = np.arange(1, 20) * 1.0
    assert np.all((t_flip - reversal > 0) & (t_flip - reversal < 0.5))
    # mid-stroke: sliding in the command's direction, the lip trailing on the stop of that side
    mid = (np.arange(20) + 0.6) / 1e-3
    angle = np.radians(16.0)
    for k, i in enumerate(mid.astype(int)):
        sign = 1 if k % 2 == 0 else -1
        assert mode[i] == SLIP
        assert np.sign(r["contact.P"][i]) == sign
        assert np.sign(r["contact.v_slip"][i]) == sign
        assert r["contact.lip_angle"][i] == pytest.approx(sign * angle, rel=1e-12)
    # through a flip the attitude passes upright (|phi| small) with the tip held (v_slip = 0)
    in_flip = mode == FLIP
    assert np.abs(r["contact.lip_angle"][in_flip]).min() < 0.02
    assert np.all(r["contact.v_slip"][in_flip] == 0.0)


def test_nominal_run_keeps_the_lip_on_its_stop_and_slides_mid_stroke(nominal_run):
    """The defaults (the calibration's fit): lip fixed, so no flip and no jump; mid-stroke the
    lip tip slides with the command, and it sticks about twice per reversal."""
    r = nominal_run
    mode = r["contact.mode"]
    assert set(np.unique(mode).tolist()) == {STICK, SLIP}
    assert np.all(r["contact.lip_angle"] == 0.0)
    for k, i in enumerate(((np.arange(20) + 0.6) / 1e-3).astype(int)):
        sign = 1 if k % 2 == 0 else -1
        assert mode[i] == SLIP and np.sign(r["contact.v_slip"][i]) == sign
    assert 19 <= r["contact.n_slip"][-1] <= 3 * 19


def test_nominal_peaks_guard_the_documented_numbers(nominal_run, flip_run):
    # docs/model.md and the README quote these: the defaults (the calibration's fit) against
    # the paper's Table 2, 4.3 / 1.5 m/s^2; with the rigid lip's flip under the servo drive its
    # landing on the rigid stop dominates
    r = nominal_run
    assert r["blade.ax_peak"][-1] == pytest.approx(4.6799, rel=1e-3)
    assert r["blade.ay_peak"][-1] == pytest.approx(1.3068, rel=1e-3)
    assert r["blade.ax_peak"][-1] >= np.abs(r["blade.ax"]).max()
    assert flip_run["blade.ax_peak"][-1] == pytest.approx(30.097, rel=1e-3)
    assert flip_run["blade.ay_peak"][-1] == pytest.approx(30.705, rel=1e-3)


def test_ideal_step_at_low_arm_force_lifts_the_blade():
    p = WiperParameters(F0=1.3, drive_model="ideal")
    r = simulate(p, square_command, 1.2, 1e-3)
    assert np.any(r["contact.mode"] == FLIGHT)
    assert r["contact.n_jump"][-1] >= 1
    assert 0.0 < r.info["t_first_jump"] < 0.01  # lifts off right after the start step
    assert np.all(r["contact.N"][r["contact.mode"] == FLIGHT] < p.N_hi + 1e-12)


def test_get_set_state_gives_identical_continuation():
    p = WiperParameters(drive_model="ideal", F0=2.0)
    st = WiperStepper(p)
    for i in range(300):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.1))
    saved = st.get_state()
    runs = []
    for _ in range(2):
        st.set_state(saved)
        outs = []
        for i in range(300, 500):
            st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.1))
            outs.append(st.outputs())
        runs.append(outs)
    assert runs[0] == runs[1]
    assert any(o["contact.mode"] == FLIGHT for o in runs[0])  # the span exercises the switching
    st.reset()
    assert st.outputs() == WiperStepper(p).outputs()


@pytest.mark.parametrize("drive", ["servo", "ideal"])
def test_communication_step_does_not_change_results_at_same_substep(drive):
    p = WiperParameters(drive_model=drive, max_substep_s=5e-5)
    fine = simulate(p, lambda t: square_command(t, stroke_s=0.25), 0.6, 1e-4)
    coarse = simulate(p, lambda t: square_command(t, stroke_s=0.25), 0.6, 1e-3)
    for k in ("blade.x", "blade.y", "blade.ax", "blade.ay", "contact.N"):
        a, b = fine[k][::10], coarse[k]
        scale = np.abs(a).max()
        assert np.abs(a - b).max() <= 1e-6 * scale, k
    assert fine["contact.n_slip"][-1] == coarse["contact.n_slip"][-1]


#: runs with many switches of every kind (the ideal step with the flip; lift-off at 2 N; high friction;
#: the ramp drive; the slope and the arm's normal spring), and the defaults
SWITCH_RUNS = {
    "ideal-flip": {"drive_model": "ideal", "lip_model": "flip"},
    "ideal-jumps-flip": {"drive_model": "ideal", "F0": 2.0, "lip_model": "flip"},
    "high-friction": {"drive_model": "servo", "mu_k": 0.56, "mu_s": 0.672, "lip_model": "flip"},
    "servo-flip": FLIP_SERVO,
    "ramp-fixed-lip": {"drive_model": "ramp", "t_rev_s": 0.01, "lip_model": "fixed", "stribeck_ratio": 1.0},
    "ramp-flip-stribeck": {"drive_model": "ramp", "t_rev_s": 0.01, "lip_model": "flip", "mu_s": 0.36,
                           "stribeck_ratio": 1.2, "v_s": 0.02},
    "slope-arm-y-flip": {"drive_model": "ideal", "F0": 2.0, "theta_G": 0.1, "k_y": 1e3, "c_y": 5.0, "lip_model": "flip"},
    "ideal-jumps-rigid": {"drive_model": "ideal", "F0": 2.0, "lip_model": "rigid_flip"},
    "defaults": {},
}



@pytest.mark.parametrize("name", ["ideal-jumps-flip", "ramp-flip-stribeck", "slope-arm-y-flip", "ideal-jumps-rigid",
                                  "defaults"])
def test_the_hot_loop_is_the_model_s_functions_at_every_substep(name):
    """run_step's hot loop inlines advance, forces and event_margins.  Run substep by substep (n = 1
    from each substep's start), every substep must give what the functions give from the same state:
    advance's every bit (state, forces, powers) and the hot loop's energy sum where no margin of
    event_margins fires, switch_substep's where one does; and stepping so must give the stepper's run
    (every bit of the state, the counts).  Where the substeps are cut (in flight, in the Stribeck zone of a slip and
    after a switch, scheme.fine_substeps), each of the r substeps of h/r is held so."""
    from wiper_model import events
    from wiper_model.model import event_margins
    from wiper_model.scheme import advance, fine_slip_speed, fine_substeps
    from wiper_model.stepper import run_step, substeps

    p = WiperParameters(**SWITCH_RUNS[name])
    ref = WiperStepper(p)
    st = WiperStepper(p)
    c, kind, dp, cap = st._c, st._kind, st._dp, events.MAX_EVENTS_PER_SUBSTEP
    dt = 1e-3
    n, h = substeps(dt, p.substep_s)
    v_fine = fine_slip_speed(c)
    stops = taken = cut = zone = 0
    modes = set()
    for k in range(1200):
        t, v = k * dt, square_command(k * dt, stroke_s=0.3)
        ref.step(t, dt, v)
        ds = ()
        if st._drive is not None:
            st._drive.begin(t, v)
            ds = st._drive.ds
        acc, cnt = (st.e_in, st.e_diss, st.e_release, st.t_first_jump, st.t_fine), (st.n_slip, st.n_jump)
        # no substep: the step's start as run_step makes it (the ideal drive's refresh)
        _, _, mode, s, sg, x, N, P, Nc, pin, pd, acc, cnt, _, _ = run_step(
            c, kind, dp, ds, st.mode, st.s, st.sg, st._st, st.N, st.P, st.Nc, *st._pw, acc, cnt, 0.0, 0.0, t, 0, h, v,
            None, cap)
        for i in range(n):
            in_zone = mode == SLIP and abs(x[5]) < v_fine
            r = fine_substeps(c, h) if mode == FLIGHT or t + i * h < acc[4] or in_zone else 1
            cut += r > 1
            zone += r > 1 and in_zone and not (mode == FLIGHT or t + i * h < acc[4])
            hr = h / r
            assert r == 1 or fine_substeps(c, hr) == 1  # so run_step takes a substep of hr as one
            for j in range(r):
                ti = t + i * h + j * hr
                hot = run_step(c, kind, dp, ds, mode, s, sg, x, N, P, Nc, pin, pd, acc, cnt, 0.0, 0.0, ti, 1, hr, v, None,
                               cap)
                end = advance(c, kind, dp, ds, mode, s, sg, x, hr, v, ti + hr)
                g = event_margins(c, mode, s, sg, end[0][0], end[0][5], end[1], end[2], end[3], end[0][4])
                modes.add(mode)
                if all(m > 0.0 for m in g):
                    taken += 1
                    assert repr(hot[5:11]) == repr(end), (k, i, j)  # repr: every bit (and -0.0 != 0.0)
                    # the hot loop's energy sums, not the switch path's
                    e = (acc[0] + (hr * end[4] + 0.5 * hr * (pin - end[4])),
                         acc[1] + (hr * end[5] + 0.5 * hr * (pd - end[5])))
                    want = (True, ti, mode, s, sg) + end + (e + acc[2:], cnt)
                else:
                    stops += 1
                    want = events.switch_substep(c, kind, dp, ds, mode, s, sg, x, N, P, Nc, pin, pd, acc, cnt, ti, hr,
                                                 v, end, None, cap)
                    want = want[:1] + (ti,) + want[2:]
                assert repr(hot[:13]) == repr(want), (k, i, j)
                _, _, mode, s, sg, x, N, P, Nc, pin, pd, acc, cnt = hot[:13]
        if st._drive is not None:
            st._drive.end(t + dt)
        st.mode, st.s, st.sg, st._st, st.N, st.P, st.Nc, st._pw = mode, s, sg, x, N, P, Nc, (pin, pd)
        st.n_slip, st.n_jump = cnt
        st.t_fine = acc[4]
        assert repr(st._st) == repr(ref._st) and (st.mode, st.n_slip, st.n_jump) == (ref.mode, ref.n_slip, ref.n_jump), k
    assert stops > 0 and taken > 10 * stops and len(modes) >= 2, (stops, taken, modes)
    # the defaults' switches step no force (mu_0 = mu_s, no flight): only their Stribeck zone is cut
    assert cut > 0 and (cut == zone) == (name == "defaults"), (cut, zone)


def test_the_stribeck_cut_gives_the_curve_s_bits():
    """Above stribeck_cut friction_coefficient takes mu = mu_k without the exp: it must be what the curve rounds to."""
    import random

    from wiper_model.model import friction_coefficient

    rng = random.Random(3)
    for _ in range(3000):
        mu_k = 10 ** rng.uniform(-2, math.log10(1.5))
        c = coeffs(WiperParameters(mu_k=mu_k, mu_s=2.0, stribeck_ratio=rng.choice([1.0 + 1e-9, rng.uniform(1.0, 1.3)])))
        assert math.isfinite(c.v_cut)
        for v in (c.v_cut * (1.0 + 1e-15), c.v_cut * 1.001, c.v_cut * 2.0):
            r = v * c.inv_v_s
            assert friction_coefficient(c, v) == c.mu_k == c.mu_k + (c.mu_0 - c.mu_k) * math.exp(-r * r), (mu_k, v)
        v = c.v_cut * 0.5
        r = v * c.inv_v_s
        assert friction_coefficient(c, v) == c.mu_k + (c.mu_0 - c.mu_k) * math.exp(-r * r) > c.mu_k


def test_import_loads_no_numpy_until_a_numpy_part_is_used():
    import subprocess
    import sys

    code = ("import sys, wiper_model; assert 'numpy' not in sys.modules, 'numpy at import'; "
            "p = wiper_model.WiperParameters(); s = wiper_model.WiperStepper(p); s.step(0.0, 1e-3, 0.25); "
            "assert 'numpy' not in sys.modules, 'numpy in stepping'; "
            "wiper_model.modal_analysis(p); assert 'numpy' in sys.modules; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_the_core_runs_no_code_from_strings_and_imports_no_compiler():
    """wiper_model/ holds no generated source: no exec, eval or compile; only the engine imports numba."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "wiper_model"
    for path in sorted(root.glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                assert node.func.id not in ("exec", "eval", "compile"), (path.name, node.lineno)
            if isinstance(node, (ast.Import, ast.ImportFrom)) and path.name != "engine.py":
                names = [a.name for a in node.names] + [getattr(node, "module", None) or ""]
                assert not any(n.split(".")[0] == "numba" for n in names), (path.name, node.lineno)
