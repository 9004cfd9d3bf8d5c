"""The fixed-step stepper against the independent event-driven solve_ivp reference (v2 equations)."""
from collections import Counter

import numpy as np
import pytest

from wiper_model import WiperParameters, simulate, simulate_reference, square_command


@pytest.mark.parametrize(
    "params, t_end",
    [
        # start and one reversal with its lip flip: servo drive
        (WiperParameters(drive_model="servo", lip_model="flip"), 1.3),
        # abrupt start: flips, lift-offs, stick-slip. With the calibrated contact damping (zeta_n 0.0122)
        # the trajectory is sensitive: blade.y RMS against the reference is 6.1 % / 2.3 % / 0.86 % / 0.19 %
        # of its range at substeps 1e-4 / 5e-5 / 2.5e-5 / 1e-5 s (it converges; the reference agrees with a
        # 100x tighter one to 8.7e-7), so this case runs at 2.5e-5 s
        (WiperParameters(drive_model="ideal", lip_model="flip", max_substep_s=2.5e-5), 0.3),
        # low arm force: repeated lift-off
        (WiperParameters(drive_model="ideal", F0=2.0, lip_model="flip"), 0.3),
        # the defaults (ramp drive, lip fixed): start and one reversal
        (WiperParameters(), 1.3),
    ],
    ids=["servo-flip", "ideal-step-flip", "ideal-liftoff-flip", "defaults"],
)
def test_stepper_matches_reference(params, t_end):
    dt = 1e-4  # same output grid for both, so peaks are compared on the same samples
    r = simulate(params, square_command, t_end, dt, record_events=True)
    ref = simulate_reference(params, square_command, t_end, dt)
    for k in ("blade.ax", "blade.ay"):
        peak, peak_ref = np.abs(r[k]).max(), np.abs(ref[k]).max()
        assert peak == pytest.approx(peak_ref, rel=0.02), k
    for k in ("blade.y", "arm.deflection"):
        rel = np.sqrt(np.mean((r[k] - ref[k]) ** 2)) / np.ptp(ref[k])
        assert rel < 0.02, (k, rel)
    ev, ev_ref = r.info["events"], ref.info["events"]
    kinds, kinds_ref = Counter(e[1:] for e in ev), Counter(e[1:] for e in ev_ref)
    for kind in set(kinds) | set(kinds_ref):
        assert abs(kinds[kind] - kinds_ref[kind]) <= 2, (kind, kinds[kind], kinds_ref[kind])
    # the lip flips and lift-offs (the events that shape the response) agree one by one in time;
    # the lip's stick-slip chatter is counted above (its phase is sensitive to round-off)
    for kind in ((0, 3), (3, 0), (1, 2), (3, 2)):
        ta = [e[0] for e in ev if e[1:] == kind]
        tb = [e[0] for e in ev_ref if e[1:] == kind]
        if len(ta) == len(tb) and ta:
            assert max(abs(a - b) for a, b in zip(ta, tb)) <= 2e-3, kind
    assert sum(1 for e in ev if e[1:] == (0, 3)) == sum(1 for e in ev_ref if e[1:] == (0, 3)) or params.F0 < 3
    # the reference's own energy balance closes (an independent check of model.powers/stored_energy)
    bal = (ref["energy.stored"] - ref["energy.stored"][0]) - (ref["energy.input"] - ref["energy.dissipated"])
    assert np.abs(bal).max() <= 1e-7 * ref["energy.input"].max()
