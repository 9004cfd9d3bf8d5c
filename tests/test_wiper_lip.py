"""The compliant lip (blade.lip_model = flip): its attitude balance, its stops, the turnover at each
reversal without a jump, force continuity, energy and convergence at the default substep, and the
rigid flip as its stiff-stop limit (docs/model.md, "The compliant lip")."""
import math

import numpy as np
import pytest

from test_wiper_model import _ring
from wiper_model import FLIP, SLIP, STICK, WiperParameters, WiperStepper, modal_analysis, simulate, square_command
from wiper_model.model import coeffs, lip_attitude, stop_law, stored_energy



def test_stop_law_is_c1_and_its_torque_is_its_energy_s_slope():
    k_s, eps, th_s = 0.64, math.radians(3.2), math.radians(12.8)
    for phi in (th_s, th_s + eps, -th_s, -(th_s + eps)):
        lo, hi = stop_law(k_s, eps, th_s, phi - 1e-9), stop_law(k_s, eps, th_s, phi + 1e-9)
        assert lo[0] == pytest.approx(hi[0], abs=1e-8) and lo[1] == pytest.approx(hi[1], abs=1e-6)
    for phi in np.linspace(-0.5, 0.5, 41):
        h = 1e-7
        slope = (stop_law(k_s, eps, th_s, phi + h)[2] - stop_law(k_s, eps, th_s, phi - h)[2]) / (2 * h)
        assert stop_law(k_s, eps, th_s, phi)[0] == pytest.approx(slope, abs=1e-7)
    assert stop_law(k_s, eps, th_s, 0.1) == (0.0, 0.0, 0.0, 0.0)  # free between the stops
    assert stop_law(k_s, eps, th_s, 0.5)[1] == k_s and stop_law(k_s, eps, th_s, 0.5)[3] == 1.0


@pytest.mark.parametrize("contact", [True, False])
def test_the_attitude_makes_the_elastic_energy_stationary(contact):
    """phi from any start minimises the stored energy at fixed (x, y, xE); its derivative by x is the
    implicit one lip_attitude returns (the stop damper's lever)."""
    c = coeffs(WiperParameters(lip_model="flip"))
    x, y, xE = 1.2e-3, -4.5e-5, -2e-4
    mode = STICK if contact else 2

    def energy(phi):
        return stored_energy(c, mode, 1.0, x, 0.0, y, 0.0, xE, 0.0, 0.0, phi)

    phis = {lip_attitude(c, contact, x, y, xE, start)[0] for start in (-1.0, 0.0, 0.3, 1.4)}
    assert max(phis) - min(phis) < 1e-11
    phi = phis.pop()
    for d in (1e-4, -1e-4):
        assert energy(phi + d) > energy(phi)
    h = 1e-9
    dphi = (lip_attitude(c, contact, x + h, y, xE, phi)[0] - lip_attitude(c, contact, x - h, y, xE, phi)[0]) / (2 * h)
    assert lip_attitude(c, contact, x, y, xE, phi)[3] == pytest.approx(dphi, rel=1e-5)


def test_rest_on_the_stop_at_the_contact_angle_and_the_stick_modes_kept():
    p = WiperParameters(lip_model="flip")
    assert math.degrees(p.phi_rest) == pytest.approx(p.theta_F_deg, abs=0.05)
    st = WiperStepper(p)
    assert st.outputs()["contact.lip_angle"] == pytest.approx(p.phi_rest, abs=1e-11) and st.outputs()["contact.P"] == pytest.approx(0.0, abs=1e-9)
    assert modal_analysis(p, "stick").f_undamped_hz == pytest.approx((92.72, 128.2), abs=0.01)
    # the stepper's own free vibration (lip stuck on its compliant stop) rings at the tuned modes
    xs, ys, modes, dt = _ring(p.replace(zeta_stop=0.0), dy=-2e-6, t_end=2.0)
    assert np.all(modes == STICK)
    for sig, f0 in ((xs, 92.72), (ys, 128.2)):
        # each mode's line: the spectrum's peak within 15 % of it (the lean couples x and y)
        spec = np.abs(np.fft.rfft((sig - sig.mean()) * np.hanning(sig.size)))
        f = np.fft.rfftfreq(sig.size, dt)
        band = (f > 0.85 * f0) & (f < 1.15 * f0)
        assert abs(f[band][np.argmax(spec[band])] - f0) <= 1.0 / (sig.size * dt)
    assert p.notes() == ()


@pytest.fixture(scope="module")
def servo_flip():
    return simulate(WiperParameters(lip_model="flip", drive_model="servo"), square_command, 4.5, 1e-4)


def test_the_lip_turns_over_once_per_reversal_without_a_jump(servo_flip):
    r = servo_flip
    phi, mode, xE = r["contact.lip_angle"], r["contact.mode"], r["contact.x_E"]
    assert not np.any(mode == FLIP)
    turns = np.flatnonzero(np.diff(np.sign(phi)) != 0) + 1
    assert turns.size == 4  # reversals at 1, 2, 3 and 4 s
    assert np.all((r.time[turns] - np.array([1.0, 2.0, 3.0, 4.0]) > 0) & (r.time[turns] - np.array([1.0, 2.0, 3.0, 4.0]) < 0.5))
    # the tip stays where it is held (no reset at the turnover) and the attitude moves continuously
    held = (mode[1:] == STICK) & (mode[:-1] == STICK)
    assert np.all(np.diff(xE)[held] == 0.0)
    assert np.abs(np.diff(phi)).max() < math.radians(0.5)
    # it leans onto the other stop: +-theta_F and a little more under the friction load
    assert math.radians(15.5) < -phi.min() < math.radians(20.0) and math.radians(15.5) < phi.max() < math.radians(20.0)


@pytest.mark.parametrize("drive", ["servo", "ramp"])
def test_contact_force_is_continuous(drive, servo_flip):
    r = servo_flip if drive == "servo" else simulate(WiperParameters(lip_model="flip", drive_model=drive), square_command,
                                                     2.5, 1e-4)
    P = r["contact.P"]
    assert np.abs(np.diff(P)).max() <= 0.10 * np.abs(P).max()
    # the rigid flip, for contrast: its landing on the rigid stop steps P
    rigid = simulate(WiperParameters(lip_model="rigid_flip", drive_model=drive), square_command, 1.5, 1e-4)["contact.P"]
    assert np.abs(np.diff(rigid)).max() > 0.5 * np.abs(rigid).max()


def test_the_ideal_step_converges_at_the_default_substep(monkeypatch):
    """Halving the substep, or the cut substeps (scheme.OMEGA_H_FINE), moves the counts by at most 5 % and
    the peaks by at most 2 % (3 reversals)."""
    from wiper_model import scheme

    h0 = WiperParameters(lip_model="flip").substep_s
    runs = []
    for h, omega_h in ((1e-4, scheme.OMEGA_H_FINE), (0.5 * h0, scheme.OMEGA_H_FINE), (1e-4, 0.5 * scheme.OMEGA_H_FINE)):
        monkeypatch.setattr(scheme, "OMEGA_H_FINE", omega_h)
        runs.append(simulate(WiperParameters(lip_model="flip", drive_model="ideal", max_substep_s=h), square_command,
                             3.3, 1e-3))
    a = runs[0]
    assert a.params.substep_s == pytest.approx(2 * runs[1].params.substep_s) and a["contact.n_jump"][-1] > 0
    for b in runs[1:]:
        for k in ("contact.n_slip", "contact.n_jump"):
            assert abs(int(a[k][-1]) - int(b[k][-1])) <= 0.05 * max(int(b[k][-1]), 1), k
        for k in ("blade.ax_peak", "blade.ay_peak"):
            assert a[k][-1] == pytest.approx(b[k][-1], rel=0.02), k


def test_the_re_stick_after_a_ramp_reversal_converges_at_the_default_substep(monkeypatch):
    """Under the default ramp the tip snaps to rest through the Stribeck zone, where the curve's
    slope makes its slip equation unstable (scheme.SLIP_FINE): with that zone cut, the switches
    around the second reversal (a re-stick, a break-away, a re-stick and a brief grazing slip) are
    the same at h and h/4, within 5 us (the grazing slip within 30 us); without it the default substep times the first re-stick
    55 us late and misses the grazing slip."""
    from wiper_model import scheme

    p = WiperParameters(lip_model="flip")

    def switches(params):
        r = simulate(params, square_command, 2.2, 1e-3, record_events=True)
        return [(t, to) for t, frm, to in r.info["events"] if t > 2.1], int(r["contact.n_slip"][-1])

    fine, n_fine = switches(p.replace(max_substep_s=p.substep_s / 4))
    ours, n_ours = switches(p)
    assert [to for _, to in fine] == [STICK, SLIP, STICK, SLIP, STICK] and n_ours == n_fine
    assert [to for _, to in ours] == [to for _, to in fine]
    err = [abs(a[0] - b[0]) for a, b in zip(ours, fine)]
    assert max(err[:3]) < 5e-6 and max(err[3:]) < 3e-5, err  # (a grazing crossing is timed less sharply)
    monkeypatch.setattr(scheme, "SLIP_FINE", 0.0)
    off, n_off = switches(p)
    assert n_off == n_fine - 1 and off[0][0] - fine[0][0] > 2e-5


def test_the_rigid_flip_is_the_stiff_stop_limit():
    """Stiffer and sharper stops bring the landing's peak up towards the rigid stop's."""
    base = {"drive_model": "servo"}
    peak = {}
    for name, p in (("compliant", WiperParameters(lip_model="flip", **base)),
                    ("stiff", WiperParameters(lip_model="flip", kappa=0.01, stop_soft_deg=0.3, **base)),
                    ("rigid", WiperParameters(lip_model="rigid_flip", **base))):
        peak[name] = simulate(p, square_command, 1.6, 1e-3)["blade.ay_peak"][-1]
    assert peak["compliant"] < 0.4 * peak["rigid"]
    assert peak["stiff"] > 2.5 * peak["compliant"] and peak["stiff"] == pytest.approx(peak["rigid"], rel=0.25)


def test_modal_tuning_refuses_an_overdamped_mode():
    """A stop damper that overdamps the y stick mode leaves modal tuning no frequency: a clear refusal
    (it divided by zero), and the x mode still tunes."""
    from scenarios.schema import ScenarioError
    from scenarios.runner import _modal_tuning

    p = WiperParameters(lip_model="flip", zeta_stop=2.0)
    with pytest.raises(ScenarioError, match=r"the y stick mode is overdamped \(damping ratio 1 >= 1\)"):
        _modal_tuning(p, "y")
    f_hz, zeta, _ = _modal_tuning(p, "x")
    assert f_hz > 50.0 and 0.0 < zeta < 0.1


def test_the_turnover_needs_friction_to_carry_the_lean_at_the_stop_s_onset():
    """With mu_s 0.36 the lip turns over at 18.5 deg (tan(15.3 deg) < 0.36) and not at 25 deg
    (tan(21.8 deg) = 0.40 >= 0.36), where notes() says so (docs/model.md, "Settings the lip refuses
    or flags")."""
    kw = {"lip_model": "flip", "drive_model": "servo", "mu_s": 0.36, "stribeck_ratio": 1.2, "v_s": 0.02}
    turns = {}
    for angle in (18.5, 25.0):
        p = WiperParameters(theta_F_deg=angle, **kw)
        phi = simulate(p, square_command, 1.6, 1e-3)["contact.lip_angle"]
        turns[angle] = int(np.sum(np.sign(phi[:-1]) * np.sign(phi[1:]) < 0))
        assert any("lip turns over" in n for n in p.notes()) == (angle == 25.0)
    assert turns == {18.5: 1, 25.0: 0}
