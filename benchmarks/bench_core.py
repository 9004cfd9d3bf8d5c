"""Benchmark: the fixed-step stepper against the event-driven solve_ivp reference, and the v2
contact physics against the v1 core, in one process.

Nominal 20 s run (the defaults, square command +-0.25 m/s, 1 s strokes), outputs every 1 ms for both.
Prints wall times, their ratios, the stepper's real-time factor and the accuracy difference.
The v1 core is read from the git history (``--v1-rev``, the last commit before contact physics
v2) into a temporary package, so both cores are timed alternately in the same run.  The v2 step
is the stepper's pure-Python hot loop (wiper_model/stepper.py; the numba engine is not timed
here); the stepper's first run in a process includes compiling the hot loops of the modes it
enters (10-20 ms each): the speed-up over the reference is given against the best of 3 later runs
and against the first; the best-of-pairs ratios do not include it.

    python benchmarks/bench_core.py [--t-end 20] [--dt 1e-3] [--v1-rev 72c01a6] [--pairs 5]
"""
from __future__ import annotations

import argparse
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from wiper_model import WiperParameters, simulate, simulate_reference, square_command

ROOT = Path(__file__).resolve().parents[1]


def load_v1(rev: str, tmp: Path):
    """The ``wiper_model`` package of commit ``rev`` imported as ``wiper_model_v1``."""
    blob = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "wiper_model"], check=True,
                          capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(tmp, filter="data")
    (tmp / "wiper_model").rename(tmp / "wiper_model_v1")
    sys.path.insert(0, str(tmp))
    return importlib.import_module("wiper_model_v1")


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=20.0, help="simulated time (s)")
    ap.add_argument("--dt", type=float, default=1e-3, help="output / communication step (s)")
    ap.add_argument("--v1-rev", default="72c01a6", help="git revision of the v1 core")
    ap.add_argument("--pairs", type=int, default=5, help="alternating v2/v1 timing pairs")
    args = ap.parse_args(argv)
    p = WiperParameters()
    w_first, fast = _timed(lambda: simulate(p, square_command, args.t_end, args.dt, record_events=True))
    w_fast = min(_timed(lambda: simulate(p, square_command, args.t_end, args.dt, record_events=True))[0]
                 for _ in range(3))
    w_ref, ref = _timed(lambda: simulate_reference(p, square_command, args.t_end, args.dt))
    print(f"nominal run: {args.t_end:g} s simulated, outputs every {args.dt:g} s, "
          f"stepper substep {p.substep_s:g} s; reference {ref.info['solver']}")
    print(f"stepper   wall {w_fast:8.3f} s   real-time factor {args.t_end / w_fast:8.1f}   (best of 3; "
          f"the process's first run, hot loops compiled: {w_first:.3f} s)")
    print(f"reference wall {w_ref:8.3f} s   real-time factor {args.t_end / w_ref:8.1f}")
    print(f"speed-up (reference / stepper): {w_ref / w_fast:.1f}x (against the first run {w_ref / w_first:.1f}x)")
    for k in ("blade.ax", "blade.ay"):
        a, b = np.abs(fast[k]).max(), np.abs(ref[k]).max()
        print(f"peak |{k}|: stepper {a:.5f}  reference {b:.5f}  rel. diff {a / b - 1:+.2e}")
    for k in ("blade.x", "blade.y"):
        rms = np.sqrt(np.mean((fast[k] - ref[k]) ** 2))
        print(f"RMS difference {k}: {rms:.3e} m")
    ka, kb = Counter(e[1:] for e in fast.info["events"]), Counter(e[1:] for e in ref.info["events"])
    print(f"switches: stepper {len(fast.info['events'])}, reference {len(ref.info['events'])}; "
          f"largest count difference of one kind {max(abs(ka[k] - kb[k]) for k in set(ka) | set(kb))}")
    bal = (ref["energy.stored"] - ref["energy.stored"][0]) - (ref["energy.input"] - ref["energy.dissipated"])
    bal_s = (fast["energy.stored"] - fast["energy.stored"][0]) - (fast["energy.input"] - fast["energy.dissipated"])
    print(f"energy balance / input: reference {np.abs(bal).max() / ref['energy.input'].max():.2e}, "
          f"stepper {np.abs(bal_s).max() / fast['energy.input'].max():.2e}")

    # v2 against v1, same parameters where both have them, alternating (best of the pairs)
    with tempfile.TemporaryDirectory() as tmp:
        v1 = load_v1(args.v1_rev, Path(tmp))
        p1 = v1.WiperParameters()
        # the drives both cores have; v2 at its defaults (the calibrated fit: lip fixed, the v1 limit of
        # the attitude) and with the lip's flip, v1 at its defaults with the same drive
        for label, kw, kw2 in (("servo", {"drive_model": "servo"}, {}),
                               ("ideal", {"drive_model": "ideal"}, {}),
                               ("servo, v2 lip flip", {"drive_model": "servo"}, {"lip_model": "flip"}),
                               ("ideal, v2 lip flip", {"drive_model": "ideal"}, {"lip_model": "flip"})):
            q2, q1 = p.replace(**kw, **kw2), p1.replace(**kw)
            t2, t1 = [], []
            for _ in range(args.pairs):
                t2.append(_timed(lambda: simulate(q2, square_command, args.t_end, args.dt))[0])
                t1.append(_timed(lambda: v1.simulate(q1, v1.square_command, args.t_end, args.dt))[0])
            print(f"v2/v1 step cost, {label} drive ({args.t_end:g} s, best of {args.pairs} alternating): "
                  f"v2 {min(t2):.3f} s, v1 {min(t1):.3f} s, ratio {min(t2) / min(t1):.2f}x "
                  f"(medians {np.median(t2) / np.median(t1):.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
