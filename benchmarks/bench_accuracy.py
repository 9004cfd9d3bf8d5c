"""Accuracy at the default substep: the energy balance and the substep convergence of event counts and peaks, for the defaults (the ramp), the S-curve, the linkage, the servo, the ideal step, the ideal step at 2 N and high friction, each with the lip fixed, with the compliant flip and with the rigid flip.

    python benchmarks/bench_accuracy.py [--t-end 20] [--cases defaults,ideal]

Each case runs ``wiper_model.simulate`` (square command +-0.25 m/s, 1 s strokes, 1 ms outputs)
at the parameters' default substep ``h``, at ``h/2``, and at ``h`` with the cut substeps of flight
and of the window after a switch halved (``wiper_model.scheme.OMEGA_H_FINE`` halved: at ``h/2`` the
cut substeps are those of ``h``). Printed per case and lip model:

- ``energy``: max over the output rows of ``|stored - stored(0) - (input - dissipated)|``
  divided by the input at the end, at ``h`` (the tolerance the model aims at is 1e-4);
- ``counts``: stick-to-slip transitions and lift-offs at ``h`` and ``h/2``, and their largest
  relative change;
- ``peaks``: peak |a_x| and |a_y| at ``h`` and ``h/2``, and their largest relative change;
- ``cut/2``: the largest relative change of the counts and of the peaks with the cut substeps halved.

Deterministic (no timing): the figures depend on the code, not on the machine.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from wiper_model import WiperParameters, scheme, simulate, square_command  # noqa: E402
from _cli import pick  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

#: case name -> WiperParameters overrides (on the defaults).
CASES = {
    "defaults": {},
    "scurve": {"drive_model": "scurve"},
    "linkage": {"drive_model": "linkage"},
    "servo": {"drive_model": "servo"},
    "ideal": {"drive_model": "ideal"},
    "ideal_2N": {"drive_model": "ideal", "F0": 2.0},
    "high_friction": {"drive_model": "servo", "mu_k": 0.56, "mu_s": 0.56 * 0.329 / 0.30,
                      "stribeck_ratio": 0.329 / 0.30},
}


def _run(params, t_end):
    r = simulate(params, square_command, t_end, 1e-3)
    e, e_in, e_d = r["energy.stored"], r["energy.input"], r["energy.dissipated"]
    balance = np.abs(e - e[0] - (e_in - e_d)).max() / max(abs(e_in[-1]), 1e-300)
    counts = (int(r["contact.n_slip"][-1]), int(r["contact.n_jump"][-1]))
    peaks = (float(r["blade.ax_peak"][-1]), float(r["blade.ay_peak"][-1]))
    return balance, counts, peaks


def _rel(a, b):
    return max(abs(x - y) / max(abs(y), 1e-300) if (x or y) else 0.0 for x, y in zip(a, b))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0, help="simulated span of each run (s)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, from {', '.join(CASES)}")
    args = ap.parse_args(argv)
    names = pick(ap, "--cases", args.cases, CASES, "case")
    print(f"{args.t_end:g} s runs, 1 ms outputs; h = the default substep, h/2 half of it")
    print(f"{'case':14s} {'lip':10s} {'h (s)':>8s} {'energy':>9s}  {'slips h, h/2':>13s} {'jumps h, h/2':>13s} "
          f"{'counts chg':>10s}  {'peak ax h, h/2':>17s} {'peak ay h, h/2':>17s} {'peaks chg':>9s}  "
          f"{'cut/2 counts, peaks':>19s}")
    for name in names:
        for lip in ("fixed", "flip", "rigid_flip"):
            p = WiperParameters(**{**CASES[name], "lip_model": lip})
            h = p.substep_s
            bal, c1, k1 = _run(p, args.t_end)
            _, c2, k2 = _run(p.replace(max_substep_s=h / 2), args.t_end)
            omega_h = scheme.OMEGA_H_FINE
            scheme.OMEGA_H_FINE = omega_h / 2
            try:
                _, c3, k3 = _run(p, args.t_end)
            finally:
                scheme.OMEGA_H_FINE = omega_h
            print(f"{name:14s} {lip:10s} {h:8.2e} {bal:9.2e}  {c1[0]:6d} {c2[0]:6d} {c1[1]:6d} {c2[1]:6d} "
                  f"{_rel(c1, c2):10.1%}  {k1[0]:8.2f} {k2[0]:8.2f} {k1[1]:8.2f} {k2[1]:8.2f} {_rel(k1, k2):9.1%}  "
                  f"{_rel(c1, c3):9.1%} {_rel(k1, k3):9.1%}",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
