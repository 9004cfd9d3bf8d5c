"""Which regime the paper's Table 2 fits: the calibration under each lip model and drive, the ramp against drives consistent with the stroke.

    python benchmarks/bench_regimes.py [--workers N] [--regimes fixed_ramp,flip_scurve]

Each regime runs ``wiper-cosim calibrate --target paper`` (``scenarios.calibrate.run_calibration``:
32 screened points, 4 starts, 5 s runs, seed 0, in process, no FMU confirmation) with five free
parameters against the paper's six targets, and prints the best cost (sum of squared weighted
residuals: weight 10 on the peaks, i.e. 10 % tolerance, 20 on the spectral-peak changes), the fitted
values, and each target against the model. Regimes: the lip fixed or the compliant flip, under the
ramp (infinite jerk at its corners), the S-curve (finite jerk) and the crank-rocker linkage at the
paper's 30 cycles/min. Deterministic (seeded; no timing), but slow: minutes per regime.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from scenarios.calibrate import run_calibration  # noqa: E402
from _cli import pick  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

DAMPING = "arm.zeta_x,contact.zeta_n"
#: regime -> (fixed settings, free parameters)
REGIMES = {
    "fixed_ramp": ({"blade.lip_model": "fixed", "drive.model": "ramp"},
                   f"drive.t_rev,contact.mu_s,contact.stribeck_ratio,{DAMPING}"),
    "fixed_scurve": ({"blade.lip_model": "fixed", "drive.model": "scurve"},
                     f"drive.t_rev=0.05:0.95,contact.mu_s,contact.stribeck_ratio,{DAMPING}"),
    "fixed_linkage_30": ({"blade.lip_model": "fixed", "drive.model": "linkage", "drive.motor_rpm": 30.0},
                         f"contact.mu_s,contact.stribeck_ratio,{DAMPING},blade.zeta_lip"),
    "flip_ramp": ({"blade.lip_model": "flip", "drive.model": "ramp"},
                  f"drive.t_rev,contact.mu_s,{DAMPING},blade.zeta_stop"),
    "flip_scurve": ({"blade.lip_model": "flip", "drive.model": "scurve"},
                    f"drive.t_rev=0.05:0.95,contact.mu_s,{DAMPING},blade.zeta_stop"),
    "flip_linkage_30": ({"blade.lip_model": "flip", "drive.model": "linkage", "drive.motor_rpm": 30.0},
                        f"contact.mu_s,contact.stribeck_ratio,{DAMPING},blade.zeta_stop"),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--regimes", default=",".join(REGIMES), help=f"comma-separated, from {', '.join(REGIMES)}")
    args = ap.parse_args(argv)
    names = pick(ap, "--regimes", args.regimes, REGIMES, "regime")
    for name in names:
        sets, free = REGIMES[name]
        doc = run_calibration("paper", free=free, sets=tuple(sets.items()), workers=args.workers)
        values = ", ".join(f"{k} {v['value']:.4g}" for k, v in doc["parameters"].items())
        print(f"{name}: cost {doc['fit']['cost']:.1f}; {values}", flush=True)
        for t in doc["targets"]:
            print(f"  {t['quantity']} {t['direction']}: paper {t['target']:.4g}, model {t['model']:.4g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
