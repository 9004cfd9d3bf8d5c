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
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = state[1]
    state[1] = (x + dx, vx, y + dy, vy, xE, vE, xB, vB, aB, ax, ay, aE)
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
    x, y, N = equilibrium(c)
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


#: The lip's flip under the servo drive (the defaults of contact physics v2 before the calibration).
FLIP_SERVO = {"drive_model": "servo", "lip_model": "flip"}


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
    """The defaults (the calibration's closest fit): lip fixed, so no flip and no jump; mid-stroke the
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
    # docs/model.md and the README quote these: the defaults (the calibration's closest fit) against
    # the paper's Table 2, 4.3 / 1.5 m/s^2; with the lip's flip under the servo drive its landing on
    # the stop dominates
    r = nominal_run
    assert r["blade.ax_peak"][-1] == pytest.approx(4.7452, rel=1e-3)
    assert r["blade.ay_peak"][-1] == pytest.approx(1.3199, rel=1e-3)
    assert r["blade.ax_peak"][-1] >= np.abs(r["blade.ax"]).max()
    assert flip_run["blade.ax_peak"][-1] == pytest.approx(30.138, rel=1e-3)
    assert flip_run["blade.ay_peak"][-1] == pytest.approx(30.624, rel=1e-3)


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


@pytest.mark.parametrize("kw", [FLIP_SERVO, {"drive_model": "ideal", "F0": 2.0, "lip_model": "flip"},
                                {"stribeck_ratio": 1.05}, {"drive_model": "ramp", "t_rev_s": 0.01, "lip_model": "flip"},
                                {"stribeck_ratio": 1.0}, {},
                                {"drive_model": "ideal", "F0": 2.0, "theta_G": 0.1, "k_y": 1e3, "c_y": 5.0, "lip_model": "flip"}],
                         ids=["servo-flip", "ideal-jumps-flip", "stribeck-step", "ramp-flip", "fixed-lip-step", "defaults",
                              "slope-arm-y-flip"])
def test_inlined_hot_loop_is_bit_identical_to_the_generic_substep(kw):
    """step() inlines _advance/forces/event_margins/powers; stepping substep by substep through the
    generic path (_substep_generic, which also handles switches) must give the same bits."""
    p = WiperParameters(**kw)
    fast, slow = WiperStepper(p), WiperStepper(p)
    dt = 1e-3
    h = dt / math.ceil(dt / p.substep_s - 1e-9)
    n_sub = int(round(dt / h))
    for i in range(400):
        t = i * dt
        v = square_command(t, stroke_s=0.1)
        fast.step(t, dt, v)
        if slow._st[7] != v and p.drive_model == "ideal":
            slow.step(t, 1e-300, v)  # refresh the base velocity exactly as step() does
            slow.set_state((t,) + slow.get_state()[1:])
        if slow._drive is not None:
            slow._drive.begin(t, v)
        for k in range(n_sub):  # the powers carried on, as step() does (where the last forces were)
            slow._st = slow._substep_generic(slow._st, t + k * h, h, v, *slow._pw)
        if slow._drive is not None:
            slow._drive.end(t + dt)
        a, b = fast.outputs(), slow.outputs()
        for key in ("blade.x", "blade.vx", "blade.y", "blade.vy", "blade.ax", "blade.ay", "contact.N",
                    "contact.P", "contact.mode", "contact.x_E", "contact.v_slip", "drive.v", "drive.x"):
            assert a[key] == b[key], (i, key)
        for key in ("energy.input", "energy.dissipated"):
            assert a[key] == pytest.approx(b[key], rel=1e-12, abs=1e-15), (i, key)
    assert fast.n_slip == slow.n_slip > 0


@pytest.mark.parametrize("kw", [FLIP_SERVO, {"drive_model": "ideal", "F0": 2.0, "lip_model": "flip"},
                                {"drive_model": "ramp", "t_rev_s": 0.01, "lip_model": "fixed", "stribeck_ratio": 1.0},
                                {"drive_model": "ideal", "F0": 2.0, "theta_G": 0.1, "k_y": 1e3, "c_y": 5.0, "lip_model": "flip"},
                                {}],
                         ids=["servo-flip", "ideal-jumps-flip", "ramp-fixed-lip", "slope-arm-y-flip", "defaults"])
def test_each_folded_hot_loop_is_its_template_with_the_flags_bound(kw):
    """The hot loop step() runs (flags folded out, unrolled by two) computes what the template
    computes with its flags bound at run time, bit for bit, on every call of a run."""
    from wiper_model import stepper

    st = WiperStepper(WiperParameters(**kw))
    drive, options, k, drv_at = stepper._loop_config(st._c, st._drive)
    seen = set()

    def checked(mode, folded):
        ns = dict(stepper._TEMPLATE_NAMESPACE, **stepper._flags(mode, drive, options))
        exec(stepper._SEGMENT_TEMPLATE, ns)
        plain = ns["make"](k, drv_at)

        def segment(*args):
            a, b = folded(*args), plain(*args)
            assert repr(a) == repr(b), mode  # repr: every bit of a float (and -0.0 != 0.0)
            seen.add(mode)
            return a
        return segment

    st._segments = {m: checked(m, st._segments[m]) for m in (STICK, SLIP, FLIGHT, FLIP)}
    for i in range(1200):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.3))
    assert seen >= ({STICK, SLIP, FLIGHT, FLIP} if kw.get("F0") == 2.0 else {STICK, SLIP})


@pytest.mark.parametrize("kw", [FLIP_SERVO, {"drive_model": "ideal", "F0": 2.0, "lip_model": "flip"},
                                {"drive_model": "ramp", "t_rev_s": 0.01, "lip_model": "fixed", "stribeck_ratio": 1.0},
                                {"drive_model": "ideal", "F0": 2.0, "theta_G": 0.1, "k_y": 1e3, "c_y": 5.0, "lip_model": "flip"}],
                         ids=["servo-flip", "ideal-jumps-flip", "ramp-fixed-lip", "slope-arm-y-flip"])
def test_each_folded_switch_locator_is_its_template_with_the_flags_bound(kw):
    """The switch locator step() runs (flags folded out) computes what its template computes with
    the flags bound at run time, bit for bit, on every call of a run."""
    from wiper_model import stepper

    st = WiperStepper(WiperParameters(**kw))
    drive, options, k, drv_at = stepper._loop_config(st._c, st._drive)
    seen = set()

    def checked(mode, folded):
        ns = dict(stepper._TEMPLATE_NAMESPACE, EVENT_TOL_S=stepper.EVENT_TOL_S, **stepper._flags(mode, drive, options))
        exec(stepper._LOCATE_TEMPLATE, ns)
        plain = ns["make"](k, drv_at)

        def locate(*args):
            a, b = folded(*args), plain(*args)
            assert repr(a) == repr(b), mode
            seen.add(mode)
            return a
        return locate

    st._locators = {m: checked(m, st._locators[m]) for m in (STICK, SLIP, FLIGHT, FLIP)}
    for i in range(1200):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.3))
    assert seen >= ({STICK, SLIP, FLIGHT, FLIP} if kw.get("F0") == 2.0 else {STICK, SLIP})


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
    "defaults": {},
}


def _switch_run(kw, n=1200, stroke_s=0.3):
    st = WiperStepper(WiperParameters(**kw), record_events=True)
    for i in range(n):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=stroke_s))
    return st


@pytest.mark.parametrize("name", sorted(SWITCH_RUNS))
def test_the_switch_locator_is_the_generic_locate_bit_for_bit(name):
    """step() finds a substep's switch with the mode's folded locator (the margins, and the regula
    falsi on the terms of forces the margin needs): on every call of a run it must give the generic
    _margins and _locate on the full _advance, every bit (theta and margin)."""
    from wiper_model import stepper

    seen = set()

    class Checked(stepper._Locators):
        def __missing__(self, mode):
            fast = super().__missing__(mode)
            c, drv = self.c, self.drv

            def locate(st, h, s, sg, N, P, Nc, end):
                got = fast(st, h, s, sg, N, P, Nc, end)
                disc, best = (mode, s, sg), (2.0, -1)
                g0 = stepper._margins(c, disc, st, N, P, Nc)
                for k, (g, _) in enumerate(stepper._margins(c, disc, *end[:4])):
                    if g <= 0.0:
                        # (t0 and v_cmd do not enter a margin: _advance's drive terms are not in any)
                        th, _ = stepper._locate(c, disc, st, h, 0.0, None if drv is None else drv, 0.0,
                                                max(g0[k][0], 0.0), g, k, end)
                        if best[1] < 0 or th < best[0]:
                            best = (th, k)
                assert repr(got) == repr(best), (disc, got, best)
                seen.add((mode, best[1]))
                return got
            self[mode] = locate
            return locate

    st = WiperStepper(WiperParameters(**SWITCH_RUNS[name]))
    st._locators = Checked(st._c, st._drive)
    st._locators.c, st._locators.drv = st._c, st._drive
    for i in range(1200):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.3))
    assert seen >= {(STICK, 1), (SLIP, 1)}, seen  # (mode, margin) located
    if st._c.flip:
        assert (STICK, 2) in seen and {FLIP} <= {m for m, _ in seen}, seen
    if name in ("ideal-jumps-flip", "slope-arm-y-flip"):
        assert seen >= {(SLIP, 0), (FLIGHT, 0), (FLIP, 0)}, seen


@pytest.mark.parametrize("name", sorted(SWITCH_RUNS))
def test_the_switch_substep_is_the_generic_substep_bit_for_bit(name, monkeypatch):
    """step() takes a substep with a switch on _substep_switch (the locator, the hot loops to the
    switch and on after it): on every such substep of a run it must give what the generic path
    (_substep_generic on model's functions) gives from the same state, every bit of the state, the
    discrete state, the counters, the energy accounts, the powers carried on and the events."""
    from wiper_model import stepper

    fast = stepper.WiperStepper._substep_switch
    p = WiperParameters(**SWITCH_RUNS[name])
    ref = WiperStepper(p, record_events=True)
    switches = []

    def discrete(s):
        return s.mode, s.s, s.sg, s.n_slip, s.n_jump, s.t_first_jump, s.e_release, s.events

    def checked(self, st, t, h, v_cmd, N, P, Nc, e_in, e_diss, pin0, pd0, trial):
        n_events = len(self.events)
        ref.set_state(self.get_state())  # (the discrete state, counters and the drive's)
        ref.N, ref.P, ref.Nc, ref.e_in, ref.e_diss = N, P, Nc, e_in, e_diss
        ref.events[:] = self.events
        got = fast(self, st, t, h, v_cmd, N, P, Nc, e_in, e_diss, pin0, pd0, trial)
        st1 = ref._substep_generic(st, t, h, v_cmd, pin0, pd0)
        want = (st1, ref.N, ref.P, ref.Nc, ref.e_in, ref.e_diss) + ref._pw
        assert repr((got, discrete(self))) == repr((want, discrete(ref))), (t, h)
        switches.append(len(self.events) - n_events)
        return got

    monkeypatch.setattr(stepper.WiperStepper, "_substep_switch", checked)
    st = _switch_run(SWITCH_RUNS[name], n=2000, stroke_s=0.3)
    assert sum(switches) == len(st.events) > 0
    if name in ("ideal-flip", "ideal-jumps-flip", "slope-arm-y-flip"):
        assert len(switches) > 100, len(switches)
    if name == "ideal-flip":
        assert max(switches) >= 2, switches  # a landing and the tip caught in one substep


@pytest.mark.parametrize("name", sorted(SWITCH_RUNS))
def test_the_output_row_is_the_generic_output_row_bit_for_bit(name):
    """output_row (diagnostics' and lip_angle's constants kept, the mode's folded stored energy) must
    give what _output_row_generic (on diagnostics, lip_angle and stored_energy) gives, every bit, after
    every step of a run."""
    st = WiperStepper(WiperParameters(**SWITCH_RUNS[name]))
    seen = set()
    for i in range(2000):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.3))
        got, want = st.output_row(), st._output_row_generic()
        assert repr(got) == repr(want), (i, st.mode)  # repr: every bit of a float (and -0.0 != 0.0)
        seen.add(st.mode)
    assert seen >= ({STICK, SLIP, FLIP} if st._c.flip else {STICK, SLIP}), seen
    if name in ("ideal-jumps-flip", "slope-arm-y-flip"):
        assert FLIGHT in seen, seen


def _fold_checked(fn, *args):
    """``fn(*args)``, or the type of the exception it raises (both sides must raise the same)."""
    try:
        return fn(*args)
    except ArithmeticError as exc:
        return type(exc)


@pytest.mark.parametrize("name", sorted(SWITCH_RUNS))
def test_the_folded_stored_energy_and_forces_powers_are_the_model_s_bit_for_bit(name, monkeypatch):
    """Each mode's folded stored energy must be model.stored_energy, and its forces_powers model.forces
    and then model.powers with the N, P forces gives, every bit: at every step's end state and at every
    switch's state (as _switch_powers takes it, in the mode it leaves and the one it enters), evaluated in
    every mode on both stops."""
    from wiper_model import stepper
    from wiper_model.model import forces, powers, stored_energy

    p = WiperParameters(**SWITCH_RUNS[name])
    st = WiperStepper(p)
    c = st._c
    checked = {"state": 0, "switch": 0}

    def check(kind, s, state):
        x, vx, y, vy, xE, vE, xB, vB = state[:8]
        for mode in (STICK, SLIP, FLIGHT, FLIP):
            for sg in (1.0, -1.0):
                got = _fold_checked(st._stored_e[mode], sg, x, vx, y, vy, xE, vE, xB)
                want = _fold_checked(stored_energy, c, mode, sg, x, vx, y, vy, xE, vE, xB)
                assert repr(got) == repr(want), (kind, mode, sg, state)
                got = _fold_checked(st._forces_powers[mode], s, sg, x, vx, y, vy, xE, vE, xB, vB)
                f = _fold_checked(forces, c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB)
                want = f if isinstance(f, type) else f + powers(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, f[3], f[4])
                assert repr(got) == repr(want), (kind, mode, sg, state)
        checked[kind] += 1

    fast = stepper.WiperStepper._switch_powers

    def switch_powers(self, state, t_event, k, N, P):
        check("switch", self.s, state)
        out = fast(self, state, t_event, k, N, P)
        check("switch", self.s, out[0])
        return out

    monkeypatch.setattr(stepper.WiperStepper, "_switch_powers", switch_powers)
    modes = set()
    for i in range(1200):
        st.step(i * 1e-3, 1e-3, square_command(i * 1e-3, stroke_s=0.3))
        check("state", st.s, st._st)
        modes.add(st.mode)
    assert checked["switch"] > 0 and modes >= {STICK, SLIP}, (checked, modes)


@pytest.mark.parametrize("lip", ["fixed", "flip"])
def test_switch_mode_s_target_table_is_event_margins_targets(lip):
    """model.switch_mode looks the target of a margin up in MARGIN_TARGETS: it must be event_margins'."""
    from wiper_model.model import MARGIN_TARGETS, event_margins

    c = coeffs(WiperParameters(lip_model=lip))
    for mode in (STICK, SLIP, FLIGHT, FLIP):
        targets = tuple(t for _, t in event_margins(c, mode, 1.0, 1.0, 1e-3, 0.1, 1.0, 0.2, 1.0, 0.0))
        assert targets == MARGIN_TARGETS[mode][:len(targets)], mode
        assert len(targets) == len(MARGIN_TARGETS[mode]) or (mode == STICK and lip == "fixed")


def test_the_stribeck_shortcut_gives_the_curve_s_bits():
    """Above _stribeck_cut the hot loop takes mu = mu_k without the exp: it must be what the curve rounds to."""
    import random

    from wiper_model.model import friction_coefficient
    from wiper_model.stepper import _stribeck_cut

    rng = random.Random(3)
    for _ in range(3000):
        mu_k = 10 ** rng.uniform(-2, math.log10(1.5))
        c = coeffs(WiperParameters(mu_k=mu_k, mu_s=2.0, stribeck_ratio=rng.choice([1.0 + 1e-9, rng.uniform(1.0, 1.3)])))
        cut = _stribeck_cut(c)
        for v in (cut * (1.0 + 1e-15), cut * 1.001, cut * 2.0):
            assert friction_coefficient(c, v) == c.mu_k, (mu_k, c.mu_0, v)


def test_import_loads_no_numpy_until_a_numpy_part_is_used():
    import subprocess
    import sys

    code = ("import sys, wiper_model; assert 'numpy' not in sys.modules, 'numpy at import'; "
            "p = wiper_model.WiperParameters(); s = wiper_model.WiperStepper(p); s.step(0.0, 1e-3, 0.25); "
            "assert 'numpy' not in sys.modules, 'numpy in stepping'; "
            "wiper_model.modal_analysis(p); assert 'numpy' in sys.modules; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
