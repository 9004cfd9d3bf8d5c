"""Benchmark: what one FMI call into the project's pythonfmu FMUs costs, and where it goes.

    python benchmarks/bench_fmi_calls.py [--calls 3000] [--blocks 25] [--fmu-dir DIR]

Both FMUs are instantiated with fmpy and initialised: the wiper at rest (every ``doStep``
costs the same; it is the core's step at rest, not the moving wiper's), the InputShaper as in
the ``shaped_zv`` scenario (ZV at the stick mode, one filter sample per 1 ms ``doStep``).  Each call below is timed as ``--blocks`` blocks of ``--calls`` calls,
the blocks of all the calls interleaved (so a slow spell of the machine hits them all), and
the fastest block is reported, in microseconds per call:

- ``fmpy``: through fmpy's ``FMU2Slave`` methods (``getReal([vr])``: builds ctypes arrays per call);
- the C function as fmpy loads it (``CDLL``: ctypes releases the GIL around the call, the
  FMU's pythonfmu layer takes it back at once), with fmpy's ``argtypes``;
- the C function from a ``PyDLL`` handle with prebuilt ctypes arguments (what the master's hot
  loop does: ``Slave.hot_functions``);
- the slave's Python method called directly on the very instance inside the FMU (found with
  ``gc``): the work no FMI layer can remove.

``C (PyDLL) - Python`` is the cost of pythonfmu's C++ layer for that call (argument lists built
with ``Py_BuildValue`` per value, the method looked up by name, the log queue checked), the
floor the master pays per call whatever it does.
"""
from __future__ import annotations

import argparse
import ctypes
import gc
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _fmus import built_fmus  # noqa: E402  (benchmarks/ is on sys.path when run as a script)

from scenarios import runner, schema  # noqa: E402
from scenarios.master import CoSimulation, Slave  # noqa: E402


def _instance(class_name):
    found = [o for o in gc.get_objects() if type(o).__name__ == class_name and getattr(o, "_phase", "") == "stepping"]
    if len(found) != 1:
        raise SystemExit(f"expected one stepping {class_name} instance in this process, found {len(found)}")
    return found[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--blocks", type=int, default=25)
    ap.add_argument("--fmu-dir", type=Path, default=None, help="default: build into a temporary folder")
    args = ap.parse_args(argv)
    with built_fmus(args.fmu_dir, "bench-fmi-") as fmus:
        return run(args, fmus)


def run(args, fmus) -> int:

    wiper = Slave(fmus["wiper"], "WiperDynamics")
    shaper = Slave(fmus["shaper"], "InputShaper")
    dt = 1e-3  # the scenarios' communication step
    shaped = runner.resolve(schema.load_scenario("shaped_zv"))
    wiper.start({}, 1e9)
    shaper.start(CoSimulation.shaper_parameters(shaped), 1e9)  # one filter sample per doStep
    w_inst, s_inst = _instance("WiperDynamics"), _instance("InputShaper")

    outs = wiper.outputs()
    reals = [v.valueReference for v in outs if v.type == "Real"]
    ints = [v.valueReference for v in outs if v.type == "Integer"]
    vr1 = (ctypes.c_uint * 1)(reals[0])
    vr_r = (ctypes.c_uint * len(reals))(*reals)
    vr_i = (ctypes.c_uint * len(ints))(*ints)
    vr_in = (ctypes.c_uint * 1)(wiper.vr("drive.v_cmd"))
    b1, b_r, b_i = (ctypes.c_double * 1)(), (ctypes.c_double * len(reals))(), (ctypes.c_int * len(ints))()
    zero = (ctypes.c_double * 1)(0.0)
    n1, nr, ni = ctypes.c_size_t(1), ctypes.c_size_t(len(reals)), ctypes.c_size_t(len(ints))

    wf, wc = wiper.fmu, wiper.fmu.component
    cd = wf._functions  # fmpy's ctypes functions (CDLL, with argtypes)
    w_set, _, w_getr, w_geti, wcv = wiper.hot_functions()
    _, w_step, _, _, _ = wiper.hot_functions()
    _, s_step, _, _, _ = shaper.hot_functions()
    clock = {"WiperDynamics": 0.0, "InputShaper": 0.0}  # each FMU's time: a doStep starts where the last ended

    def steps(slave, way):
        key = slave.name
        inst = w_inst if slave is wiper else s_inst
        step = {"fmpy": lambda c, t, h, _: slave.fmu.doStep(t, h), "C (CDLL)": slave.fmu._functions["fmi2DoStep"],
                "C (PyDLL)": w_step if slave is wiper else s_step}.get(way)
        comp = ctypes.c_void_p(slave.fmu.component) if way == "C (PyDLL)" else slave.fmu.component

        def run(n):
            t = clock[key]
            if step is None:  # the slave's own method
                for _ in range(n):
                    inst.do_step(t, dt)
                    t += dt
            else:
                for _ in range(n):
                    step(comp, t, dt, 1)
                    t += dt
            clock[key] = t
        return run

    def loop(f):
        def run(n):
            for _ in range(n):
                f()
        return run

    rl, il, inl = list(reals), list(ints), [vr_in[0]]
    cases = {
        "getReal, 1 value": {
            "fmpy": loop(lambda: wf.getReal([reals[0]])),
            "C (CDLL)": loop(lambda: cd["fmi2GetReal"](wc, vr1, 1, b1)),
            "C (PyDLL)": loop(lambda: w_getr(wcv, vr1, n1, b1)),
            "Python": loop(lambda: w_inst.get_real([rl[0]])),
        },
        f"getReal, {len(reals)} values": {
            "fmpy": loop(lambda: wf.getReal(reals)),
            "C (CDLL)": loop(lambda: cd["fmi2GetReal"](wc, vr_r, len(reals), b_r)),
            "C (PyDLL)": loop(lambda: w_getr(wcv, vr_r, nr, b_r)),
            "Python": loop(lambda: w_inst.get_real(list(rl))),
        },
        f"getInteger, {len(ints)} values": {
            "fmpy": loop(lambda: wf.getInteger(ints)),
            "C (CDLL)": loop(lambda: cd["fmi2GetInteger"](wc, vr_i, len(ints), b_i)),
            "C (PyDLL)": loop(lambda: w_geti(wcv, vr_i, ni, b_i)),
            "Python": loop(lambda: w_inst.get_integer(list(il))),
        },
        "setReal, 1 value": {
            "fmpy": loop(lambda: wf.setReal(inl, [0.0])),
            "C (CDLL)": loop(lambda: cd["fmi2SetReal"](wc, vr_in, 1, zero)),
            "C (PyDLL)": loop(lambda: w_set(wcv, vr_in, n1, zero)),
            "Python": loop(lambda: w_inst.set_real(list(inl), [0.0])),
        },
        "doStep (InputShaper, ZV)": {k: steps(shaper, k) for k in ("fmpy", "C (CDLL)", "C (PyDLL)", "Python")},
        "doStep (WiperDynamics, rest)": {k: steps(wiper, k) for k in ("fmpy", "C (CDLL)", "C (PyDLL)", "Python")},
    }
    best = {(c, k): float("inf") for c, ways in cases.items() for k in ways}
    for _ in range(args.blocks):
        for c, ways in cases.items():
            for k, run in ways.items():
                t0 = time.perf_counter()
                run(args.calls)
                best[(c, k)] = min(best[(c, k)], (time.perf_counter() - t0) / args.calls)
    errors = [r.text() for s in (wiper, shaper) for r in s.log if r.status >= 2]
    if errors:
        raise SystemExit("an FMI call failed during the benchmark: " + errors[0])
    ways = list(next(iter(cases.values())))
    assert all(list(w) == ways for w in cases.values())
    print(f"fastest of {args.blocks} interleaved blocks of {args.calls} calls, us per call")
    print(f"{'call':30s}" + "".join(f"{k:>12s}" for k in ways) + f"{'C(PyDLL)-Python':>17s}")
    for c in cases:
        row = [1e6 * best[(c, k)] for k in ways]
        print(f"{c:30s}" + "".join(f"{v:12.2f}" for v in row) + f"{row[2] - row[3]:17.2f}")
    filt, u = s_inst._filter, 0.25
    core = float("inf")
    for _ in range(args.blocks):
        t0 = time.perf_counter()
        for _ in range(args.calls):
            filt.step(u)
        core = min(core, (time.perf_counter() - t0) / args.calls)
    print(f"the InputShaper's core filter alone (StreamingShaper.step, same shaper): {1e6 * core:.2f} us per sample")
    wiper.close()
    shaper.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
