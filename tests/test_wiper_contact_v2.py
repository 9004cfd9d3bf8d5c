"""Contact physics v2 invariants (docs/model.md): slip at the lip tip, flight is flight, energy closes,
switch counts converge, the contact angle acts through the lip flip, no parameter inside its range
makes the explicit substep diverge."""
import math

import numpy as np
import pytest

from wiper_model import FLIGHT, FLIP, MODE_NAMES, SLIP, STICK, PARAMETER_SPECS, WiperParameters, WiperStepper, simulate, square_command
from wiper_model.model import coeffs, forces

#: The invariant cases run with the compliant lip's flip (it turns over at every reversal), the rigid
#: flip (every mode reachable), and the defaults (lip fixed).
CASES = {
    "servo": {"drive_model": "servo", "lip_model": "flip"},
    "ideal-step": {"drive_model": "ideal", "lip_model": "flip"},
    "ideal-liftoff-2N": {"drive_model": "ideal", "F0": 2.0, "lip_model": "flip"},
    "high-friction": {"drive_model": "servo", "mu_k": 0.56, "mu_s": 0.672, "lip_model": "flip"},
    "servo-rigid": {"drive_model": "servo", "lip_model": "rigid_flip"},
    "ideal-liftoff-2N-rigid": {"drive_model": "ideal", "F0": 2.0, "lip_model": "rigid_flip"},
    "defaults": {},
}
#: The flip study's friction: the flip needs tan(theta_F) < mu_s, and the calibrated mu_s = 0.329
#: allows it only below 18.2 deg, so the paper's 18.5 deg needs the v2 choice mu_s = 0.36.
FLIP_18 = {"lip_model": "rigid_flip", "drive_model": "servo", "mu_s": 0.36, "stribeck_ratio": 1.2, "v_s": 0.02}


def _walk(params, t_end, dt=1e-3):
    """Step the core and yield (stepper, outputs) after every step."""
    st = WiperStepper(params)
    for i in range(int(round(t_end / dt))):
        st.step(i * dt, dt, square_command(i * dt))
        yield st, st.outputs()


@pytest.mark.parametrize("case", sorted(CASES))
def test_contact_invariants(case):
    p = WiperParameters(**CASES[case])
    c = coeffs(p)
    seen = set()
    signs = set()
    for st, o in _walk(p, 2.2):
        signs.add(o["contact.lip_angle"] > 0.0)
        mode, N, P, vE = o["contact.mode"], o["contact.N"], o["contact.P"], o["contact.v_slip"]
        seen.add(mode)
        if mode == SLIP:
            # the friction law's direction is the lip tip's velocity: friction power never positive
            assert st.s * vE > 0.0
            x, vx, y, vy, xE, vE_, xB, vB = st._st[:8]
            # force of the glass on the lip tip, from one evaluation at the step's end state (the
            # outputs N, P are the last substep's, evaluated at its predicted velocities)
            _, _, aE, _, P_end = forces(c, SLIP, st.s, st.sg, x, vx, y, vy, xE, vE_, xB, vB, st._st[12])[:5]
            friction = c.m_l * aE - P_end
            assert friction * vE <= 1e-6
        elif mode == STICK:
            assert abs(P) <= p.mu_s * N * (1 + 1e-9) + 1e-9
            assert vE == 0.0
        elif mode == FLIGHT:
            assert N == 0.0
        else:
            assert mode == FLIP and vE == 0.0 and abs(o["contact.lip_angle"]) <= math.radians(p.theta_F_deg) + 1e-12
    assert ({STICK, SLIP, FLIP} if p.lip_model == "rigid_flip" else {STICK, SLIP}) <= seen
    assert p.lip_model != "flip" or signs == {True, False}  # the compliant lip turns over
    if p.lip_model == "flip":
        assert FLIP not in seen
    if case == "ideal-liftoff-2N":
        assert FLIGHT in seen


# The trapezoidal energy accounts close to O(h^2) (next test); the substeps are cut in flight and
# after every switch (scheme.fine_substeps), which is what closes the ideal step's at the default
# substep (before the cut, 2.2 s of it left 5.0e-4 of the input, 1.5e-3 with repeated lift-off).
@pytest.mark.parametrize("lip", ["fixed", "flip", "rigid_flip"])
@pytest.mark.parametrize("case", [c for c in CASES if not c.endswith("-rigid")])
def test_energy_balance_closes_at_the_default_substep(case, lip):
    p = WiperParameters(**{**CASES[case], "lip_model": lip})
    assert p.max_substep_s == 1e-4 and p.substep_s == (1e-4 if lip != "flip" else 0.25 / p.omega_max)
    r = simulate(p, square_command, 2.2, 1e-3)
    E, Ein, Ed = r["energy.stored"], r["energy.input"], r["energy.dissipated"]
    bal = (E - E[0]) - (Ein - Ed)
    assert np.abs(bal).max() <= 1e-4 * Ein.max(), np.abs(bal).max() / Ein.max()
    assert np.all(np.diff(Ed) >= -1e-12)  # dissipation only grows


def test_energy_balance_error_is_second_order_in_the_substep(monkeypatch):
    """Halving the substep and the cut substep (OMEGA_H_FINE) quarters the balance's error."""
    from wiper_model import scheme

    errs = []
    for h, omega_h in ((1e-4, scheme.OMEGA_H_FINE), (5e-5, scheme.OMEGA_H_FINE / 2)):
        monkeypatch.setattr(scheme, "OMEGA_H_FINE", omega_h)
        p = WiperParameters(drive_model="ideal", max_substep_s=h)
        r = simulate(p, square_command, 1.2, 1e-3)
        bal = (r["energy.stored"] - r["energy.stored"][0]) - (r["energy.input"] - r["energy.dissipated"])
        errs.append(np.abs(bal).max())
    assert errs[1] < errs[0] / 3, errs


def test_the_cut_takes_flight_and_the_window_after_a_switch_in_substeps_of_the_rule():
    """In flight, in slip below fine_slip_speed and up to fine_window after a switch a substep h is
    taken as r = fine_substeps substeps of h / r (every bit as r steps of h / r with the cut off);
    elsewhere as one."""
    from wiper_model.scheme import OMEGA_H_FINE, fine_slip_speed, fine_substeps, fine_window

    p = WiperParameters(drive_model="ideal", F0=2.0)
    c = coeffs(p)
    h = p.substep_s
    r = fine_substeps(c, h)
    assert r == 8 and h / r * math.sqrt(c.k_t / c.m_l) <= OMEGA_H_FINE and fine_substeps(c, h / r) == 1
    assert fine_window(c) == pytest.approx(1 / 94.3, rel=0.01)  # the arm's stick x-mode period
    assert fine_slip_speed(c) == 2 * p.v_s and fine_slip_speed(coeffs(p.replace(stribeck_ratio=1.0))) == 0.0
    seen = {}
    for i in range(26000):
        if i % 13000 == 0:  # 1.3 s of the ideal step at 2 N (mostly in flight), then at 8.3 N
            st = WiperStepper(p if i == 0 else p.replace(F0=8.3))
        t = (i % 13000) * h
        v = square_command(t)
        before = st.get_state()
        mode, t_fine = before[2], before[-1]
        st.step(t, h, v)
        after = st.get_state()
        if after[2] != mode or after[8:10] != before[8:10] or before[1][7] != v:
            continue  # a switch or a command change in it: the hot-loop test holds those
        zone = mode == SLIP and abs(before[1][5]) < fine_slip_speed(c)
        cut = mode == FLIGHT or t < t_fine or zone
        st.set_state(before[:-1] + (-math.inf,))  # the window off
        k = r if cut else 1
        for j in range(k):
            st.step(t + j * (h / k), h / k, v)
        assert repr(st.get_state()[1]) == repr(after[1]), (i, cut)
        seen[cut, MODE_NAMES[mode]] = seen.get((cut, MODE_NAMES[mode]), 0) + 1
        if zone and not (mode == FLIGHT or t < t_fine):
            seen["zone only"] = seen.get("zone only", 0) + 1
        st.set_state(after)
    assert {(True, "flight"), (True, "stick"), (True, "slip"), (False, "slip"), "zone only"} <= set(seen), seen


def test_ideal_step_with_the_rigid_flip_converges_at_the_default_substep(monkeypatch):
    """Halving the substep, or the cut substep, changes the ideal step's counts by at most 5 % and its
    peaks by at most 2 % (6 s: five reversals, two with a long train of hops; the compliant lip's:
    tests/test_wiper_lip.py)."""
    from wiper_model import scheme

    runs = []
    for h, omega_h in ((1e-4, scheme.OMEGA_H_FINE), (5e-5, scheme.OMEGA_H_FINE), (1e-4, scheme.OMEGA_H_FINE / 2)):
        monkeypatch.setattr(scheme, "OMEGA_H_FINE", omega_h)
        r = simulate(WiperParameters(drive_model="ideal", lip_model="rigid_flip", max_substep_s=h), square_command, 6.0,
                     1e-3)
        runs.append([r[k][-1] for k in ("contact.n_slip", "contact.n_jump", "blade.ax_peak", "blade.ay_peak")])
    base = runs[0]
    assert base[0] > 100 and base[1] > 300  # the trains of hops are there
    for other in runs[1:]:
        assert all(abs(a - b) <= 0.05 * b for a, b in zip(other[:2], base[:2])), runs
        assert all(abs(a - b) <= 0.02 * b for a, b in zip(other[2:], base[2:])), runs


def test_switch_counts_converge_with_the_substep_for_the_ideal_step():
    counts = []
    for h in (1e-4, 5e-5, 2.5e-5):
        r = simulate(WiperParameters(drive_model="ideal", max_substep_s=h), square_command, 3.0, 1e-3,
                     record_events=True)
        counts.append((int(r["contact.n_slip"][-1]), int(r["contact.n_jump"][-1])))
        dwell = np.diff([e[0] for e in r.info["events"]])
        assert np.sum(dwell < 1e-6) <= 2  # no Zeno cascade of geometrically shrinking dwells
    for a, b in zip(counts, counts[1:]):
        assert abs(a[0] - b[0]) <= 2 and abs(a[1] - b[1]) <= 2, counts


def test_contact_angle_acts_through_the_flip_geometry():
    peaks = {}
    for lip in ("rigid_flip", "fixed"):
        for angle in (9.0, 18.5):
            r = simulate(WiperParameters(**{**FLIP_18, "theta_F_deg": angle, "lip_model": lip}), square_command, 1.6, 1e-3)
            peaks[lip, angle] = r["blade.ay_peak"][-1]
    # with the flip the angle changes the reversal's normal-direction peak several-fold ...
    assert peaks["rigid_flip", 18.5] > 2.0 * peaks["rigid_flip", 9.0]
    # ... and without an attitude (the v1 limit) it acts only through the preloads
    assert peaks["fixed", 18.5] == pytest.approx(peaks["fixed", 9.0], rel=0.25)


@pytest.mark.parametrize("name, value", [("f_stick_x_hz", 500.0), ("f_stick_y_hz", 500.0), ("zeta_x", 0.9),
                                         ("c_y", 1e3), ("m_lip", 1e-4), ("f_drive_hz", 100.0), ("kappa", 0.01)])
def test_extreme_values_inside_the_ranges_stay_finite(name, value):
    kw = {name: value}
    if name == "f_stick_x_hz":
        kw.update(f_stick_x_hz=400.0, f_stick_y_hz=500.0)
    p = WiperParameters(**kw)
    assert p.substep_s <= 0.25 / p.omega_max + 1e-18
    r = simulate(p, square_command, 0.3, 1e-3)
    for k in ("blade.x", "blade.y", "blade.ax", "contact.N", "energy.stored"):
        assert np.all(np.isfinite(r[k])) and np.abs(r["blade.x"]).max() < 1.0, k


def test_every_range_bound_is_accepted():
    """Declared bounds are inclusive: each one alone is a valid parameter value."""
    for s in PARAMETER_SPECS:
        for v in (s.lo, s.hi):
            if v is None:
                continue
            kw = {s.field: v}
            if s.field == "mu_s" and v < 0.36:
                kw.update(mu_k=v, stribeck_ratio=1.0)
            if s.field == "mu_k":
                kw.update(mu_s=max(0.36, 1.2 * v))
            if s.field == "stribeck_ratio":
                kw.update(mu_s=0.3 * v)
            if s.field == "n_lo_frac" and v > 2e-3:
                kw.update(n_hi_frac=0.2)
            if s.field == "n_hi_frac" and v < 1e-3:
                kw.update(n_lo_frac=1e-5)
            if s.field in ("f_stick_x_hz", "f_stick_y_hz", "k_c", "kappa", "m_x", "m_y", "theta_H_deg", "l_a", "l_b", "l_c", "k_y"):
                continue  # coupled through the tuned stiffnesses: covered by test_wiper_errors
            WiperParameters(**kw)


def test_a_lip_leaning_beyond_the_friction_angle_does_not_flip():
    """The flip needs the held tip to carry N tan(theta_F) against the lean; when the static
    friction cannot (tan(theta_F) >= mu_s) the tip slips first and the lip is dragged the wrong
    way through the reversal (the chatter regime of a set lip): no flip, and the contact angle
    then acts only through the preloads."""
    p = WiperParameters(**{**FLIP_18, "theta_F_deg": 25.0})  # tan(25 deg) = 0.466 > 0.36
    r = simulate(p, square_command, 2.5, 1e-3)
    assert not np.any(r["contact.mode"] == FLIP)
    assert np.all(np.abs(r["contact.lip_angle"]) == pytest.approx(math.radians(25.0), rel=1e-12))
    q = WiperParameters(**{**FLIP_18, "theta_F_deg": 18.5})  # tan(18.5 deg) = 0.335 < 0.36: flips at each reversal
    assert np.sum(np.diff((simulate(q, square_command, 2.5, 1e-3)["contact.mode"] == FLIP).astype(int)) == 1) == 2
    # the calibrated friction (mu_s = 0.329 < tan(18.5 deg) = 0.335) cannot hold the tip: no flip at 18.5 deg
    cal = WiperParameters(theta_F_deg=18.5, lip_model="rigid_flip", drive_model="servo")
    assert not np.any(simulate(cal, square_command, 2.5, 1e-3)["contact.mode"] == FLIP)
    # notes() says so exactly where the lip cannot flip, with the angle a flip needs
    assert len(p.notes()) == 1 and "never flips" in p.notes()[0] and "contact.angle < 19.8 deg" in p.notes()[0]
    assert len(cal.notes()) == 1 and "contact.angle < 18.21 deg or contact.mu_s > 0.3346" in cal.notes()[0]
    assert q.notes() == () and cal.replace(lip_model="fixed").notes() == () and WiperParameters().notes() == ()
