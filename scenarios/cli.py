"""``wiper-cosim``: build the FMUs, run scenarios and studies, reproduce the paper, compare CSVs.

Exit codes: 0 success; 1 ``compare`` found a mismatch; 2 bad command line, scenario or
parameters (nothing was run); 3 the co-simulation failed (an FMU returned Discard, Error or
Fatal: the message names the FMU, the time and the FMU's log); 130 interrupted.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

__all__ = ["main", "build_parser"]

EXIT_OK, EXIT_MISMATCH, EXIT_USAGE, EXIT_SIM, EXIT_INTERRUPT = 0, 1, 2, 3, 130

FMU_NAMES = {"wiper": "WiperDynamics.fmu", "shaper": "InputShaper.fmu"}


def _default_fmu_dir() -> Path:
    return Path(os.environ.get("WIPER_COSIM_FMU_DIR", "dist"))


def ensure_fmus(fmu_dir, rebuild: bool = False, log=None, stale: str = "rebuild") -> dict:
    """Paths of the two FMUs in ``fmu_dir``, building them there first if one is missing.

    An FMU records the digest of the sources it bundles; when ``build_fmu`` is importable, one
    built from other sources than the project's as they are now is rebuilt
    (``stale="rebuild"``) or used as it is with a warning through ``log`` (``stale="warn"``).
    """
    if stale not in ("rebuild", "warn"):
        raise ValueError(f"stale = {stale!r} is not allowed: must be 'rebuild' or 'warn'")
    fmu_dir = Path(fmu_dir)
    paths = {k: fmu_dir / v for k, v in FMU_NAMES.items()}
    try:
        import build_fmu
    except ImportError:
        build_fmu = None
    missing = [p.name for p in paths.values() if not p.is_file()]
    old = []
    if build_fmu is not None and not rebuild and not missing:
        old = [p.name for k, p in paths.items() if build_fmu.built_digest(p) != build_fmu.source_digest(k)]
        if old and stale == "warn":
            if log:
                log(f"warning: {', '.join(old)} in {fmu_dir} built from other sources than these; "
                    f"used as they are (`wiper-cosim build --out {fmu_dir}` rebuilds them)")
            old = []
    if rebuild or missing or old:
        if build_fmu is None:
            raise RuntimeError(
                f"the FMUs are not in {fmu_dir} and build_fmu is not importable: run `wiper-cosim build` "
                "from the project folder, or pass --fmu-dir"
            )
        if log:
            why = (f" ({', '.join(old)} built from other sources than these)" if old else "")
            log(f"building the FMUs into {fmu_dir}{why} ...")
        try:
            built = build_fmu.build_all(fmu_dir)
        except OSError as exc:
            raise RuntimeError(f"cannot build the FMUs into {fmu_dir}: {exc}") from None
        paths = {k: Path(built[k]) for k in ("wiper", "shaper")}
    return {k: str(p) for k, p in paths.items()}


def command_fmus(fmu_dir, log=None) -> dict:
    """``ensure_fmus`` for a command's ``--fmu-dir``: in the default folder (``./dist`` or
    ``$WIPER_COSIM_FMU_DIR``) FMUs of other sources are rebuilt; in a folder the user named
    they are used as they are, with a warning (they may be there on purpose)."""
    fmu_dir = Path(fmu_dir)
    return ensure_fmus(fmu_dir, log=log, stale="rebuild" if fmu_dir == _default_fmu_dir() else "warn")


def _say(msg):
    print(msg, file=sys.stderr)


def _backend(args):
    from .sweep import BackendSpec

    if getattr(args, "in_process", False):
        return BackendSpec("in-process")
    fmus = command_fmus(args.fmu_dir, log=_say)
    return BackendSpec("fmu", fmus["wiper"], fmus["shaper"])


# -- commands -----------------------------------------------------------------------------
def cmd_build(args) -> int:
    paths = ensure_fmus(args.out, rebuild=True, log=_say)
    for k, p in paths.items():
        print(f"{k}: {p}")
    return EXIT_OK


def cmd_list(args) -> int:
    from .schema import builtin_scenarios, load_scenario

    rows = []
    for name, path in builtin_scenarios().items():
        sc = load_scenario(path)
        kind = "study" if sc.is_study else "run"
        shaper = ",".join(sc.sweep["methods"]) if sc.is_study else sc.shaper["method"]
        rows.append((name, kind, shaper, sc.description))
    w = max(len(r[0]) for r in rows)
    for name, kind, shaper, desc in rows:
        print(f"{name.ljust(w)}  {kind:5}  {shaper:8}  {desc}")
    return EXIT_OK


def write_run(out_dir, result) -> dict:
    """Write ``timeseries.csv`` and ``metrics.json`` of one run into ``out_dir`` (atomically)."""
    from . import io as rio

    out_dir = Path(out_dir)
    doc = {"run": result.spec.to_dict(), "metrics": result.metrics, "info": result.info}
    with rio.AtomicGroup() as group:  # both files, or neither (an old pair stays a pair)
        rio.write_csv(out_dir / "timeseries.csv", result.columns, group=group)
        rio.write_json(out_dir / "metrics.json", doc, group=group)
    return doc


def _summary(m) -> str:
    nx, ny = m["noise"]["x"], m["noise"]["y"]
    vx, vy = m["vibration"]["x"], m["vibration"]["y"]
    lines = [
        f"  peak |a|           x {nx['peak_abs_accel']:.4g} m/s^2   y {ny['peak_abs_accel']:.4g} m/s^2",
        f"  spectral peak      x {vx['spectral_peak_amplitude_m'] * 1e3:.4g} mm at {vx['spectral_peak_frequency_hz']:.4g} Hz"
        f"   y {vy['spectral_peak_amplitude_m'] * 1e3:.4g} mm at {vy['spectral_peak_frequency_hz']:.4g} Hz",
    ]
    if vx["residual_mean_m"] is not None:
        lines.append(
            f"  residual vibration x {vx['residual_mean_m'] * 1e3:.4g} mm   y {vy['residual_mean_m'] * 1e3:.4g} mm"
            " (mean over reversals)"
        )
    ss, j = m["stick_slip"], m["jump"]
    first = "-" if j["first_time_s"] is None else f"{j['first_time_s']:.4g} s"
    lines.append(
        f"  stick fraction {ss['stick_fraction']:.3f}, stick->slip {ss['stick_to_slip']}, "
        f"jumps {j['count']} (first {first}, lifted {j['lifted_time_s']:.4g} s)"
    )
    return "\n".join(lines)


def _validated(sc):
    """Resolve ``sc`` (validating it) without a backend; None when its tuning needs a run first."""
    from .runner import resolve

    if sc.shaper["tuning"] == "identify" and sc.shaper["method"] != "none":
        resolve(sc, method="none")  # the wiper parameters at least
        return None
    return resolve(sc)


def cmd_run(args) -> int:
    from .runner import resolve_scenario
    from .schema import ScenarioError, load_scenario
    from .sweep import make_backend

    sc = load_scenario(args.scenario, args.set)
    if sc.is_study:
        raise ScenarioError(f"{sc.source}: is a study ([sweep]): run it with `wiper-cosim sweep {args.scenario}`")
    spec = _validated(sc)  # parameters and shaper checked by the cores before any FMU exists
    backend_spec = _backend(args)
    be = make_backend(backend_spec)
    try:
        if spec is None:  # identify tuning: needs a run first
            spec = resolve_scenario(sc, be)
        res = be.run(spec, progress=not args.no_progress)
    finally:
        be.close()
    out = Path(args.out) if args.out else Path("results") / sc.name
    write_run(out, res)
    print(f"{sc.name}: {spec.n_steps} steps of {spec.dt:g} s through {res.info['backend']}"
          + (f", shaper {spec.shaper.method} at {spec.shaper.f_hz:.5g} Hz, zeta {spec.shaper.zeta:.3g} ({spec.shaper.tuning})"
             if spec.shaper.shaped else ", unshaped"))
    print(_summary(res.metrics))
    print(f"wrote {out / 'timeseries.csv'} and {out / 'metrics.json'}")
    return EXIT_OK


def sweep_rows(results) -> list:
    """One flat row per run of a study: its coordinates and headline metrics."""
    rows = []
    for r in results:
        m = r.metrics
        row = {k: v for k, v in r.spec.label}
        for d in ("x", "y"):
            row[f"peak_accel_{d}"] = m["noise"][d]["peak_abs_accel"]
            for band, lv in m["noise"][d]["bands"].items():
                # empty when the band reaches above the step's Nyquist frequency (see metrics.json)
                row[f"{band}_rms_{d}"] = lv["rms"] if lv["complete"] else None
            row[f"spectral_peak_{d}_m"] = m["vibration"][d]["spectral_peak_amplitude_m"]
            row[f"spectral_peak_{d}_hz"] = m["vibration"][d]["spectral_peak_frequency_hz"]
            row[f"residual_{d}_m"] = m["vibration"][d]["residual_mean_m"]
        row["stick_fraction"] = m["stick_slip"]["stick_fraction"]
        row["stick_to_slip"] = m["stick_slip"]["stick_to_slip"]
        row["jumps"] = m["jump"]["count"]
        row["first_jump_s"] = m["jump"]["first_time_s"]
        row["lifted_s"] = m["jump"]["lifted_time_s"]
        row["shaper_f_hz"] = r.spec.shaper.f_hz if r.spec.shaper.shaped else None
        row["shaper_zeta"] = r.spec.shaper.zeta if r.spec.shaper.shaped else None
        rows.append(row)
    return rows


def cmd_sweep(args) -> int:
    from . import io as rio
    from .runner import identify_tuning, resolve_study
    from .schema import ScenarioError, load_scenario
    from .sweep import make_backend, run_many

    overrides = list(args.set)
    data_sweep = []
    if args.param:
        if not args.values:
            raise ScenarioError("--param needs --values V1,V2,...")
        data_sweep = [f"sweep.parameter={args.param}",
                      "sweep.values=[" + ",".join(v.strip() for v in args.values.split(",")) + "]"]
    if args.methods:
        data_sweep.append("sweep.methods=[" + ",".join(f'"{m.strip()}"' for m in args.methods.split(",")) + "]")
    sc = load_scenario(args.scenario, data_sweep + overrides)
    if not sc.is_study:
        raise ScenarioError(f"{sc.source}: has no [sweep] table: give --param NAME --values V1,V2,...")
    needs_id = sc.shaper["tuning"] == "identify" and any(m != "none" for m in sc.sweep["methods"])
    specs = None if needs_id else resolve_study(sc)  # validated before any FMU exists
    if needs_id:
        resolve_study(sc, identified={"f_hz": sc.shaper["f_hz"], "zeta": sc.shaper["zeta"]})
    backend_spec = _backend(args)
    if specs is None:
        be = make_backend(backend_spec)
        try:
            identified = identify_tuning(sc, be)
        finally:
            be.close()
        specs = resolve_study(sc, identified)
    out = Path(args.out) if args.out else Path("results") / sc.name
    _say(f"{sc.name}: {len(specs)} runs on "
         + (f"Dask at {args.dask}" if args.dask else f"{min(args.workers or os.cpu_count() or 1, len(specs))} worker(s)"))
    done = [0]

    def tick(i, r):
        done[0] += 1
        if not args.no_progress and sys.stderr.isatty():
            _say(f"  [{done[0]}/{len(specs)}] {r.spec.name}")

    results = run_many(specs, backend_spec, workers=args.workers, dask_address=args.dask, keep=(),
                       on_result=tick)
    rows = sweep_rows(results)
    with rio.AtomicGroup() as group:  # both files, or neither
        rio.write_rows_csv(out / "sweep.csv", rows, group=group)
        rio.write_json(out / "sweep.json", {"scenario": sc.to_dict(),
                                            "runs": [{"run": r.spec.to_dict(), "metrics": r.metrics}
                                                     for r in results]}, group=group)
    print(f"wrote {out / 'sweep.csv'} ({len(rows)} runs) and {out / 'sweep.json'}")
    return EXIT_OK


def cmd_paper(args) -> int:
    from .paper import run_paper

    run_paper(args.out, lambda: _backend(args), workers=args.workers, dask_address=args.dask,
              overrides=args.set, log=_say)
    return EXIT_OK


def cmd_compare(args) -> int:
    from . import io as rio

    base = None
    if args.tolerances:
        try:
            base = rio.Tolerances.from_dict(json.loads(Path(args.tolerances).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise rio.ResultsError(f"{args.tolerances}: cannot read tolerances: {exc}") from None
    tol = rio.parse_tolerances(args.rtol, args.atol, base)
    signals = [s.strip() for s in args.signals.split(",")] if args.signals else None
    rep = rio.compare(args.ref, args.new, tol, signals)
    print(rep.text())
    return EXIT_OK if rep.ok else EXIT_MISMATCH


# -- parser -------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="wiper-cosim",
        description="Co-simulate the windscreen-wiper FMUs (after Salim et al.): scenarios, studies, the paper's results.",
        epilog="exit codes: 0 ok, 1 compare mismatch, 2 bad input, 3 co-simulation failed, 130 interrupted",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def fmu_opts(q):
        q.add_argument("--fmu-dir", default=_default_fmu_dir(), type=Path,
                       help="where the FMUs are (built there if missing; in the default folder also when built "
                            "from other sources; default: $WIPER_COSIM_FMU_DIR or ./dist)")
        q.add_argument("--in-process", action="store_true",
                       help="run the same loop on the cores instead of the FMUs (reference/debugging)")
        q.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="override a parameter (arm.F0=5) or a scenario key (time.t_end=2, shaper.method=zvd)")
        q.add_argument("--no-progress", action="store_true", help="no progress output")

    def pool_opts(q):
        q.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
        q.add_argument("--dask", metavar="ADDRESS", default=None,
                       help="run on an existing Dask distributed scheduler (needs the 'distributed' package)")

    q = sub.add_parser("build", help="build dist/WiperDynamics.fmu and dist/InputShaper.fmu")
    q.add_argument("--out", default=_default_fmu_dir(), type=Path, help="output folder (default ./dist)")
    q.set_defaults(func=cmd_build)

    q = sub.add_parser("list", help="list the built-in scenarios and studies")
    q.set_defaults(func=cmd_list)

    q = sub.add_parser("run", help="co-simulate one scenario: DIR/timeseries.csv and DIR/metrics.json")
    q.add_argument("scenario", metavar="SCENARIO", help="a built-in name (see `list`) or a TOML file")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/NAME)")
    fmu_opts(q)
    q.set_defaults(func=cmd_run)

    q = sub.add_parser("sweep", help="run a study (a scenario with [sweep], or --param/--values): DIR/sweep.csv")
    q.add_argument("scenario", metavar="SCENARIO")
    q.add_argument("--param", metavar="NAME", help="parameter to sweep (structured name, e.g. arm.F0)")
    q.add_argument("--values", metavar="V1,V2,...", help="comma-separated values of --param")
    q.add_argument("--methods", metavar="M1,M2", help="shaper methods at every value (e.g. none,zv)")
    q.add_argument("--out", metavar="DIR", help="output folder (default results/NAME)")
    fmu_opts(q)
    pool_opts(q)
    q.set_defaults(func=cmd_sweep)

    q = sub.add_parser("paper", help="reproduce the paper's study: table2.csv, parametric CSVs, figures, report.md")
    q.add_argument("--out", metavar="DIR", default=Path("results") / "paper", type=Path)
    fmu_opts(q)
    pool_opts(q)
    q.set_defaults(func=cmd_paper)

    q = sub.add_parser("compare", help="compare two result CSVs with per-signal tolerances (exit 1 on mismatch)")
    q.add_argument("ref", metavar="REF.csv")
    q.add_argument("new", metavar="NEW.csv")
    q.add_argument("--rtol", action="append", default=[], metavar="[SIGNAL=]VALUE",
                   help="relative tolerance, for all signals or one (repeatable; default 1e-6)")
    q.add_argument("--atol", action="append", default=[], metavar="[SIGNAL=]VALUE",
                   help="absolute tolerance, for all signals or one (repeatable; default 0)")
    q.add_argument("--tolerances", metavar="FILE.json",
                   help='tolerances file {"rtol":..,"atol":..,"signals":{NAME:{"rtol":..,"atol":..}}}')
    q.add_argument("--signals", metavar="A,B", help="compare only these signals")
    q.set_defaults(func=cmd_compare)

    from .ssp import add_export_ssp_parser

    add_export_ssp_parser(sub)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .io import ResultsError
    from .master import CoSimError
    from .schema import ScenarioError

    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        _say("interrupted")
        return EXIT_INTERRUPT
    except CoSimError as exc:
        _say(f"wiper-cosim: co-simulation failed: {exc}")
        return EXIT_SIM
    except (ScenarioError, ResultsError) as exc:
        _say(f"wiper-cosim: {exc}")
        return EXIT_USAGE
    except ValueError as exc:  # ParameterError, ShaperError, bad option values
        _say(f"wiper-cosim: {exc}")
        return EXIT_USAGE
    except RuntimeError as exc:
        _say(f"wiper-cosim: {exc}")
        return EXIT_SIM


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
