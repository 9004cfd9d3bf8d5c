"""Calibration (issue 12): fit chosen free parameters of the wiper model to targets.

``calibrate(targets, free, ...)`` minimises the weighted residuals of the targets with
``scipy.optimize.least_squares`` (trust-region reflective, box bounds) from several starts (the
base point and a seeded Latin hypercube: reproducible), on short runs of the in-process core
(the map's runs and metrics, :mod:`scenarios.shaping_map`), and returns the best point with
an uncertainty for every parameter and a warning for every parameter the targets do not
determine.  The run function is one injectable callable (``run_batch(specs) -> [RunResult]``):
the finite-difference Jacobian is one batch, so a pool or a compiled engine runs it in parallel.

Targets (:data:`QUANTITIES`), each for a direction ``x`` or ``y``, with a weight:

- magnitudes: ``peak_acceleration`` (m/s^2, unshaped run), ``peak_acceleration_shaped`` (with the
  ZV shaper on the x stick mode, the paper's), ``spectral_peak_frequency`` (Hz, unshaped);
  residual ``weight * ln(model / target)`` (weight = 1 / the relative tolerance);
- changes (fractions, shaped against unshaped; -0.25 is a 25 % cut): ``peak_acceleration_change``,
  ``spectral_peak_change``, ``residual_change``; residual ``weight * (model - target)``;
- a measured acceleration trace (``value`` = a CSV file with ``time`` and ``blade.ax`` /
  ``blade.ay``, or ``acceleration``; time in s from the command's start, uniform): ``trace_time``,
  residual ``weight * (a_model(t_i) - a(t_i)) / (rms(a) sqrt(n))``, or ``trace_spectrum``, the
  Welch spectra 50 Hz to min(1000 Hz, Nyquist) compared in log10, ``weight * (lg S_model - lg S) / sqrt(k)``:
  each trace counts as one target of its weight.  A trace is fitted by an unshaped run as long as it.

The built-in target ``paper`` is Table 2 of Salim et al. (``paper_reported.csv``): the peaks x / y
without and with ZV shaping (weight 10: a 10 % tolerance) and the changes of the spectral peak
(weight 20: 0.05).  Table 2's spectral amplitudes are in "mm/Hz", a unit our amplitude spectrum
(m) has no counterpart for: only their changes are fitted.

Uncertainty: one sigma from the Jacobian at the best point, ``cov = (J^T J)^-1`` in the bounded
coordinates, with the weights read as inverse tolerances (not rescaled by the misfit: a fit that
cannot reach its targets is reported by its residuals and ``chi2_per_dof``).  A parameter is
"not determined" when its one-sigma interval spans more than half its bounds or it moves no
target at all.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .shaping_map import SHORT_T_END_S, CoreRuns, make_spec, run_metrics

__all__ = [
    "CalibrationError", "QUANTITIES", "PLAUSIBLE_BOUNDS", "DRIVE_ONLY", "Target", "Trace", "FreeParameter",
    "paper_targets", "read_targets", "read_trace", "parse_free", "default_free", "Problem", "calibrate",
    "confirm", "FmuRuns", "PAPER_WEIGHTS",
]


class CalibrationError(ValueError):
    """Bad calibration input: names the file, row and column (or the option) and what is allowed."""


@dataclass(frozen=True)
class Quantity:
    kind: str          # magnitude | change | trace
    unit: str
    shaped: bool       # needs the shaped run
    description: str


QUANTITIES = {
    "peak_acceleration": Quantity("magnitude", "m/s^2", False, "peak |a| over the unshaped run"),
    "peak_acceleration_shaped": Quantity("magnitude", "m/s^2", True, "peak |a| with the ZV shaper (x stick mode)"),
    "spectral_peak_frequency": Quantity("magnitude", "Hz", False, "frequency of the vibration's spectral peak, unshaped"),
    "peak_acceleration_change": Quantity("change", "1", True, "shaped / unshaped peak |a| - 1"),
    "spectral_peak_change": Quantity("change", "1", True, "shaped / unshaped spectral peak of the vibration - 1"),
    "residual_change": Quantity("change", "1", True, "shaped / unshaped residual vibration - 1"),
    "trace_time": Quantity("trace", "m/s^2", False, "a measured acceleration trace, fitted in time"),
    "trace_spectrum": Quantity("trace", "m/s^2", False, "a measured acceleration trace, fitted in spectrum (Welch)"),
}
DIRECTIONS = ("x", "y")
TARGET_COLUMNS = ("quantity", "direction", "value", "weight")
#: Weights of the built-in paper target: 1/tolerance (10 % on a peak, 0.05 on a change).
PAPER_WEIGHTS = {"magnitude": 10.0, "change": 20.0}

#: Default bounds of the candidate parameters: physically plausible for a passenger-car wiper
#: (``--free NAME=LO:HI`` overrides them within the parameter's declared range).
PLAUSIBLE_BOUNDS = {
    "drive.t_rev": (0.02, 0.5),        # s; every real drive reverses in more than 20 ms (docs/drives.md)
    "drive.f_hz": (0.5, 21.6),         # Hz; the servo with an equivalent reversal of 20 ms to 0.87 s
    "drive.zeta": (0.5, 2.0),
    "drive.motor_rpm": (20.0, 84.0),   # rev/min; FMVSS 104 and service manuals (docs/drives.md)
    "contact.mu": (0.11, 0.56),        # the paper's study range
    "contact.mu_s": (0.3, 1.2),
    "contact.stribeck_ratio": (1.0, 2.0),
    "contact.v_s": (0.002, 0.1),       # m/s
    "contact.angle": (9.0, 18.5),      # deg, the paper's study range
    "contact.zeta_n": (0.01, 0.2),
    "arm.zeta_x": (0.01, 0.2),
    "arm.F0": (1.3, 10.5),             # N, the paper's study range
    "blade.zeta_lip": (0.05, 1.0),
    "blade.m_lip": (2e-4, 5e-3),       # kg
    "blade.k_c": (2e3, 5e4),           # N/m
    "blade.kappa": (0.2, 5.0),
    "blade.l_a": (1e-3, 5e-3),
    "blade.l_b": (1e-3, 5e-3),
    "blade.l_c": (2e-3, 1e-2),
    "blade.zeta_stop": (0.01, 0.5),    # the compliant lip's stop damper (chosen 0.1)
    "blade.stop_soft": (1.0, 8.0),     # deg
    "blade.k_hinge": (1e-3, 0.1),      # N m/rad
}
#: Parameters that act only with some drives: freeing one with another drive is refused.
DRIVE_ONLY = {
    "drive.t_rev": ("ramp", "scurve"), "drive.f_hz": ("servo",), "drive.zeta": ("servo",),
    **{n: ("linkage",) for n in ("drive.crank", "drive.coupler", "drive.rocker", "drive.ground", "drive.arm",
                                 "drive.motor_rpm", "drive.v_nom")},
}
#: The default free parameters: the drive's reversal knob, then friction and damping.
_DEFAULT_FREE = {"ramp": "drive.t_rev", "scurve": "drive.t_rev", "servo": "drive.f_hz", "linkage": "drive.motor_rpm",
                 "ideal": None}
_DEFAULT_FREE_REST = ("contact.mu_s", "contact.stribeck_ratio", "arm.zeta_x")


# -- targets ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Trace:
    path: str
    column: str
    t: np.ndarray = field(repr=False)
    a: np.ndarray = field(repr=False)

    @property
    def dt(self) -> float:
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))


@dataclass(frozen=True)
class Target:
    quantity: str
    direction: str
    value: float | None      # None for a trace
    weight: float
    source: str
    trace: Trace | None = None

    @property
    def kind(self) -> str:
        return QUANTITIES[self.quantity].kind

    @property
    def label(self) -> str:
        return f"{self.quantity} {self.direction}"


def paper_targets(reference_dir=None) -> list:
    """Table 2 of the paper (``paper_reported.csv``) as targets, weights :data:`PAPER_WEIGHTS`."""
    from .paper import find_reference_dir

    path = find_reference_dir(reference_dir) / "paper_reported.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        rows = {(r["quantity"], r["direction"]): r for r in csv.DictReader(fh)}
    out = []
    for d in DIRECTIONS:
        r = rows[("peak_acceleration", d)]
        src = f"{path.name}: {r['source']}"
        out.append(Target("peak_acceleration", d, float(r["without_shaping"]), PAPER_WEIGHTS["magnitude"], src))
        out.append(Target("peak_acceleration_shaped", d, float(r["with_shaping"]), PAPER_WEIGHTS["magnitude"], src))
    for d in DIRECTIONS:
        r = rows[("spectral_peak_amplitude", d)]
        change = float(r["with_shaping"]) / float(r["without_shaping"]) - 1.0
        out.append(Target("spectral_peak_change", d, change, PAPER_WEIGHTS["change"],
                          f"{path.name}: {r['source']}: {r['with_shaping']} / {r['without_shaping']} {r['unit']} - 1"))
    return out


def _number(text, where, what="a finite number") -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        v = float("nan")
    if not math.isfinite(v):
        raise CalibrationError(f"{where}: {text!r} is not allowed: must be {what}")
    return v


def read_targets(path) -> list:
    """Targets from a CSV file with the columns ``quantity, direction, value, weight`` (others
    are ignored).  Rows are numbered as a spreadsheet shows them: the header is row 1."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the target file: {exc}") from None
    if not rows:
        raise CalibrationError(f"{path}, row 1: empty file: a target file needs the columns " + ", ".join(TARGET_COLUMNS))
    header = [h.strip() for h in rows[0]]
    missing = [c for c in TARGET_COLUMNS if c not in header]
    if missing:
        raise CalibrationError(f"{path}, row 1: missing column(s) {', '.join(missing)}: a target file needs the "
                               "columns " + ", ".join(TARGET_COLUMNS))
    col = {c: header.index(c) for c in TARGET_COLUMNS}
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        cells = {c: (row[j].strip() if j < len(row) else "") for c, j in col.items()}
        where = lambda c: f"{path}, row {i}, column {c}"  # noqa: E731
        q = cells["quantity"]
        if q not in QUANTITIES:
            raise CalibrationError(f"{where('quantity')}: {q!r} is not a target quantity: must be one of "
                                   + ", ".join(QUANTITIES))
        d = cells["direction"]
        if d not in DIRECTIONS:
            raise CalibrationError(f"{where('direction')}: {d!r} is not allowed: must be x or y")
        w = _number(cells["weight"], where("weight"), "a finite number > 0")
        if w <= 0:
            raise CalibrationError(f"{where('weight')}: {cells['weight']!r} is not allowed: must be a finite number > 0")
        kind = QUANTITIES[q].kind
        if kind == "trace":
            if not cells["value"]:
                raise CalibrationError(f"{where('value')}: empty: a {q} target names a trace file (CSV with time "
                                       f"and blade.a{d})")
            tpath = Path(cells["value"])
            if not tpath.is_absolute():
                tpath = path.parent / tpath
            out.append(Target(q, d, None, w, f"{path}, row {i}", read_trace(tpath, d, where("value"))))
            continue
        v = _number(cells["value"], where("value"))
        if kind == "magnitude" and v <= 0:
            raise CalibrationError(f"{where('value')}: {cells['value']!r} is not allowed: a {q} must be > 0")
        if kind == "change" and v <= -1:
            raise CalibrationError(f"{where('value')}: {cells['value']!r} is not allowed: a change must be > -1 "
                                   "(a fraction: -0.25 is a 25 % cut)")
        out.append(Target(q, d, v, w, f"{path}, row {i}"))
    if not out:
        raise CalibrationError(f"{path}: no target rows below the header")
    return out


def read_trace(path, direction: str, referenced_from: str = "") -> Trace:
    """A measured acceleration trace: columns ``time`` and ``blade.a<direction>`` (or
    ``acceleration``), a uniform time base, at least 64 samples."""
    path = Path(path)
    ref = f" (named in {referenced_from})" if referenced_from else ""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the trace{ref}: {exc}") from None
    if not rows:
        raise CalibrationError(f"{path}, row 1: empty trace file{ref}")
    header = [h.strip() for h in rows[0]]
    want = f"blade.a{direction}"
    column = want if want in header else ("acceleration" if "acceleration" in header else None)
    missing = [c for c, ok in (("time", "time" in header), (want, column is not None)) if not ok]
    if missing:
        raise CalibrationError(f"{path}, row 1: missing column(s) {', '.join(missing)}{ref}: a trace needs the "
                               f"columns time and {want} (or acceleration)")
    it, ia = header.index("time"), header.index(column)
    t, a = [], []
    for i, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        for j, name, dest in ((it, "time", t), (ia, column, a)):
            dest.append(_number(row[j] if j < len(row) else "", f"{path}, row {i}, column {name}"))
    if len(t) < 64:
        raise CalibrationError(f"{path}: {len(t)} samples: a trace needs at least 64{ref}")
    t, a = np.asarray(t), np.asarray(a)
    steps = np.diff(t)
    dt = steps[0]
    if not dt > 0:
        raise CalibrationError(f"{path}, row 3, column time: the time must increase (step {dt:g} s){ref}")
    bad = np.flatnonzero(np.abs(steps - dt) > 1e-6 * dt)
    if bad.size:
        k = int(bad[0])
        raise CalibrationError(
            f"{path}, row {k + 3}, column time: the time base is not uniform: step {steps[k]:.9g} s where the first "
            f"step is {dt:.9g} s{ref} (resample the trace to a fixed step)")
    if t[0] < 0:
        raise CalibrationError(f"{path}, row 2, column time: {t[0]:g} is not allowed: the time counts from the "
                               f"command's start, >= 0{ref}")
    return Trace(str(path), column, t, a)


# -- free parameters ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class FreeParameter:
    """A free parameter on ``[lo, hi]``; the fit sees ``u`` in [0, 1] (log-spaced when the bounds span
    a decade or more)."""

    name: str
    lo: float
    hi: float
    log: bool
    unit: str

    def value(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return float(self.lo * (self.hi / self.lo) ** u)
        return float(self.lo + u * (self.hi - self.lo))

    def u(self, value: float) -> float:
        v = min(max(float(value), self.lo), self.hi)
        if self.log:
            return math.log(v / self.lo) / math.log(self.hi / self.lo)
        return (v - self.lo) / (self.hi - self.lo)

    def dvalue_du(self, u: float) -> float:
        return self.value(u) * math.log(self.hi / self.lo) if self.log else self.hi - self.lo


def _specs_by_name():
    from wiper_model import PARAMETER_SPECS

    return {s.name: s for s in PARAMETER_SPECS}


def parse_free(text: str, drive_model: str) -> list:
    """``--free NAME[=LO:HI],...`` -> free parameters (default bounds :data:`PLAUSIBLE_BOUNDS`, else
    the parameter's range).  Unknown names, bounds outside a parameter's range, ``LO >= HI`` and
    parameters that do not act with ``drive_model`` are refused (:class:`CalibrationError`)."""
    specs = _specs_by_name()
    out, seen = [], set()
    for item in (p.strip() for p in text.split(",")):
        if not item:
            continue
        name, _, bounds = item.partition("=")
        name = name.strip()
        if name not in specs:
            raise CalibrationError(f"--free {item!r}: {name!r} is not a model parameter: must be one of "
                                   + ", ".join(sorted(specs)))
        if name in seen:
            raise CalibrationError(f"--free {item!r}: {name} is given twice")
        seen.add(name)
        if name in DRIVE_ONLY and drive_model not in DRIVE_ONLY[name]:
            raise CalibrationError(f"--free {item!r}: {name} has no effect with drive.model = {drive_model!r}: it acts "
                                   f"with drive.model = {' or '.join(repr(m) for m in DRIVE_ONLY[name])}")
        spec = specs[name]
        if bounds:
            lo_t, sep, hi_t = bounds.partition(":")
            if not sep:
                raise CalibrationError(f"--free {item!r}: bounds must be LO:HI")
            lo = _number(lo_t, f"--free {item!r}: LO")
            hi = _number(hi_t, f"--free {item!r}: HI")
        else:
            lo, hi = PLAUSIBLE_BOUNDS.get(name, (spec.lo, spec.hi))
        if not lo < hi:
            raise CalibrationError(f"--free {item!r}: bounds [{lo:g}, {hi:g}] are not allowed: must be LO < HI")
        if lo < spec.lo or hi > spec.hi:
            raise CalibrationError(f"--free {item!r}: bounds [{lo:g}, {hi:g}] are outside the range of {name}: "
                                   f"must be within [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        out.append(FreeParameter(name, float(lo), float(hi), lo > 0 and hi / lo >= 10.0, spec.unit))
    if not out:
        raise CalibrationError("--free: no parameter given: name at least one (NAME or NAME=LO:HI)")
    return out


def default_free(drive_model: str) -> str:
    """The default ``--free`` text for a drive: its reversal knob, ``mu_s``, the Stribeck ratio, ``zeta_x``."""
    first = _DEFAULT_FREE.get(drive_model)
    return ",".join(([first] if first else []) + list(_DEFAULT_FREE_REST))


# -- the problem ------------------------------------------------------------------------------------
FAILED_RESIDUAL = 100.0
#: The polish stage's difference step is the starts' step over this.
POLISH_FACTOR = 3.0


class Problem:
    """Targets, free parameters and the base point: residuals of a set of points in one batch."""

    def __init__(self, targets, free, base_names: dict, run_batch, *, t_end: float = SHORT_T_END_S,
                 dt: float = 1e-3, shaper: str = "zv"):
        self.targets = list(targets)
        self.free = list(free)
        self.base = dict(base_names)
        self.run_batch = run_batch
        self.t_end, self.dt, self.shaper = float(t_end), float(dt), shaper
        self.needs_shaped = any(QUANTITIES[t.quantity].shaped for t in self.targets)
        self.needs_unshaped = any(t.kind != "trace" for t in self.targets)
        self.n_evals = 0
        self.n_failed = 0
        self.clamped = 0

    # the parameters of a point
    def names_at(self, u) -> dict:
        names = dict(self.base)
        for p, ui in zip(self.free, u):
            names[p.name] = p.value(ui)
        mu_k, mu_s, ratio = names["contact.mu"], names["contact.mu_s"], names["contact.stribeck_ratio"]
        if mu_k * ratio > mu_s:  # mu_0 = ratio mu_k may not exceed mu_s: the ratio is clamped
            names["contact.stribeck_ratio"] = max(1.0, mu_s / mu_k)
            self.clamped += 1
        return names

    def _specs(self, names: dict) -> list:
        specs = []
        if self.needs_unshaped:
            specs.append(("none", make_spec(names, "none", t_end=self.t_end, dt=self.dt, name="calibrate[none]")))
        if self.needs_shaped:
            specs.append(("shaped", make_spec(names, self.shaper, t_end=self.t_end, dt=self.dt,
                                              name=f"calibrate[{self.shaper}]")))
        for i, t in enumerate(self.targets):
            if t.trace is not None:
                dt = t.trace.dt if 1e-5 <= t.trace.dt < self.dt else self.dt
                t_end = round(t.trace.t[-1] / dt + 0.5) * dt + dt  # covers the last sample
                specs.append((i, make_spec(names, "none", t_end=max(t_end, 3.0), dt=dt, name=f"calibrate[trace {i}]")))
        return specs

    def model_values(self, points) -> list:
        """For each point ``u``: ``(values, message)``; ``values[i]`` is target ``i``'s model value
        (a trace: its residual block), None where a run failed."""
        from wiper_model import ParameterError

        plans = []
        for u in points:
            try:
                plans.append(self._specs(self.names_at(u)))
            except (ParameterError, ValueError) as exc:
                plans.append(str(exc))
        flat = [s for plan in plans if not isinstance(plan, str) for _, s in plan]
        results = iter(self.run_batch(flat)) if flat else iter(())
        out = []
        for plan in plans:
            self.n_evals += 1
            if isinstance(plan, str):
                self.n_failed += 1
                out.append((None, plan))
                continue
            got = {role: (spec, next(results)) for role, spec in plan}
            bad = [r.message for _, r in got.values() if not r.success]
            if bad:
                self.n_failed += 1
                out.append((None, bad[0]))
                continue
            try:
                out.append((self._values(got), ""))
            except (ValueError, KeyError) as exc:
                self.n_failed += 1
                out.append((None, f"metrics: {exc}"))
        return out

    def _values(self, got: dict) -> list:
        m = {role: run_metrics(spec, res.columns) for role, (spec, res) in got.items() if not isinstance(role, int)}
        vals = []
        for i, t in enumerate(self.targets):
            d = t.direction
            if t.quantity == "peak_acceleration":
                vals.append(m["none"][f"peak_a{d}"])
            elif t.quantity == "peak_acceleration_shaped":
                vals.append(m["shaped"][f"peak_a{d}"])
            elif t.quantity == "spectral_peak_frequency":
                vals.append(m["none"][f"spectral_peak_f_{d}"])
            elif t.quantity == "peak_acceleration_change":
                vals.append(m["shaped"][f"peak_a{d}"] / m["none"][f"peak_a{d}"] - 1.0)
            elif t.quantity == "spectral_peak_change":
                vals.append(m["shaped"][f"spectral_peak_{d}"] / m["none"][f"spectral_peak_{d}"] - 1.0)
            elif t.quantity == "residual_change":
                vals.append(m["shaped"][f"residual_{d}"] / m["none"][f"residual_{d}"] - 1.0)
            else:
                spec, res = got[i]
                vals.append(trace_residual(t, res.columns))
        return vals

    def residual_vector(self, values) -> np.ndarray:
        """The weighted residuals of one point's values (module doc); a failed point gets
        :data:`FAILED_RESIDUAL` in every entry."""
        parts = []
        for t, v in zip(self.targets, values if values is not None else [None] * len(self.targets)):
            if values is None or v is None:
                n = 1 if t.trace is None else _trace_len(t)
                parts.append(np.full(n, FAILED_RESIDUAL))
            elif t.kind == "magnitude":
                parts.append(np.array([t.weight * math.log(max(v, 1e-300) / t.value)]))
            elif t.kind == "change":
                parts.append(np.array([t.weight * (v - t.value)]))
            else:
                parts.append(t.weight * np.asarray(v))
        return np.concatenate(parts) if parts else np.empty(0)

    def residuals_many(self, points) -> list:
        return [self.residual_vector(v) for v, _ in self.model_values(points)]


def _welch(t, a, dt):
    from scipy.signal import welch

    n = a.size
    nper = int(min(n, max(64, round(0.25 / dt))))
    f, p = welch(a - a.mean(), fs=1.0 / dt, nperseg=nper)
    return f, p


def _spectrum_band(trace: Trace):
    f, p = _welch(trace.t, trace.a, trace.dt)
    hi = min(1000.0, 0.5 / trace.dt * 0.999)
    sel = (f >= 50.0) & (f <= hi)
    return sel, p


def _trace_len(t: Target) -> int:
    if t.quantity == "trace_time":
        return t.trace.t.size
    sel, _ = _spectrum_band(t.trace)
    return int(np.sum(sel))


def trace_residual(target: Target, columns: dict) -> np.ndarray:
    """The unweighted residual block of a trace target against a run's columns (module doc)."""
    tr = target.trace
    tm = np.asarray(columns["time"], dtype=float)
    am = np.interp(tr.t, tm, np.asarray(columns[f"blade.a{target.direction}"], dtype=float))
    if target.quantity == "trace_time":
        rms = float(np.sqrt(np.mean(tr.a ** 2))) or 1.0
        return (am - tr.a) / (rms * math.sqrt(tr.t.size))
    sel, p_meas = _spectrum_band(tr)
    _, p_mod = _welch(tr.t, am, tr.dt)
    floor = 1e-12 * float(np.max(p_meas[sel])) if np.any(sel) else 1e-30
    k = max(int(np.sum(sel)), 1)
    return (np.log10(p_mod[sel] + floor) - np.log10(p_meas[sel] + floor)) / math.sqrt(k)


# -- the fit ----------------------------------------------------------------------------------------
def _jacobian(problem: Problem, u, f0, step: float):
    """Forward differences in ``u`` (away from a bound), every perturbed point in one batch."""
    pts, hs = [], []
    for j in range(len(u)):
        h = step if u[j] + step <= 1.0 else -step
        p = np.array(u, dtype=float)
        p[j] += h
        pts.append(p)
        hs.append(h)
    cols = problem.residuals_many(pts)
    return np.column_stack([(c - f0) / h for c, h in zip(cols, hs)])


def _starts(problem: Problem, n: int, seed: int, screen: int = 0) -> tuple:
    """The base point and ``n - 1`` more starts: a seeded Latin hypercube of ``max(screen, n - 1)``
    points, of which the ``n - 1`` with the lowest cost are kept (all evaluated in one batch when
    ``screen`` > 0: the objective is rough, so local fits from the screened points find basins the
    base point's fit misses).  Returns ``(starts, screened)``; ``screened`` lists ``(u, cost)``."""
    from scipy.stats import qmc

    base = np.array([p.u(problem.base[p.name]) for p in problem.free])
    if n <= 1:
        return [base], []
    pts = list(qmc.LatinHypercube(d=len(problem.free), seed=seed).random(max(screen, n - 1)))
    if screen <= 0:
        return [base] + pts[: n - 1], []
    costs = [0.5 * float(r @ r) for r in problem.residuals_many(pts)]
    order = sorted(range(len(pts)), key=lambda i: (costs[i], i))
    return [base] + [pts[i] for i in order[: n - 1]], [(pts[i], costs[i]) for i in order]


def _uncertainty(problem: Problem, u, J):
    """One-sigma uncertainties (physical units) and the determined flags from the Jacobian in ``u``."""
    n = len(problem.free)
    JtJ = J.T @ J
    cov = np.linalg.pinv(JtJ, rcond=1e-10)
    sig_u = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    col = np.linalg.norm(J, axis=0)
    out = []
    for j, p in enumerate(problem.free):
        moves = col[j] > 1e-9
        s_u = sig_u[j] if moves else math.inf
        determined = bool(moves and s_u <= 0.5)
        out.append({"sigma_u": float(s_u), "uncertainty": float(s_u * p.dvalue_du(u[j])) if moves else None,
                    "determined": determined, "moves_targets": bool(moves)})
    return out, cov[:n, :n]


#: Two fitted points closer than this in every unit coordinate ``u`` are the same local minimum.
MINIMUM_TOL_U = 0.02
#: Profile-likelihood intervals: points per parameter, Gauss-Newton iterations for the others at
#: each, and the cost rise that bounds the interval (cost = chi^2 / 2 with the weights read as
#: inverse tolerances: 0.5 is the one-sigma, 68 % interval of one parameter).
PROFILE_POINTS = 9
PROFILE_ITERATIONS = 3
PROFILE_DELTA_COST = 0.5


def minima(problem: "Problem", runs) -> list:
    """Every distinct local minimum the starts (and the polish) ended in, lowest cost first:
    ``[{"cost", "parameters": {name: value}, "stages": [...]}, ...]``."""
    found = []
    for k, r in enumerate(runs):
        u = np.clip(r["fit"].x, 0.0, 1.0)
        label = f"{r['stage']} {k + 1}"
        for m in found:
            if np.max(np.abs(m["u"] - u)) < MINIMUM_TOL_U:
                m["stages"].append(label)
                if r["fit"].cost < m["cost"]:
                    m["u"], m["cost"] = u, float(r["fit"].cost)
                break
        else:
            found.append({"u": u, "cost": float(r["fit"].cost), "stages": [label]})
    found.sort(key=lambda m: m["cost"])
    return [{"cost": m["cost"], "parameters": {p.name: p.value(a) for p, a in zip(problem.free, m["u"])},
             "stages": m["stages"]} for m in found]


def profile_intervals(problem: "Problem", u_best, cost_best: float, width, step: float) -> dict:
    """The profile-likelihood interval of each free parameter: along a grid of its values around
    the best point (``width[j]`` either side in ``u``, within the bounds), the others re-fitted
    by :data:`PROFILE_ITERATIONS` Gauss-Newton steps (every grid point of every parameter in one
    batch per step), and the interval where the profiled cost stays within
    :data:`PROFILE_DELTA_COST` of the best. ``{name: {"lo", "hi", "lo_open", "hi_open",
    "profile": [[value, cost], ...], "below_best"}}``; ``*_open``: the interval reaches the end of the
    grid (the bound, or ``width``) without the cost rising that far; ``below_best``: ``[value, cost]``
    of the lowest profiled point where it is below ``cost_best`` (the best is then not the lowest
    point of its neighbourhood), else None."""
    n = len(u_best)
    grid = []
    for j in range(n):
        lo, hi = max(0.0, u_best[j] - width[j]), min(1.0, u_best[j] + width[j])
        for v in sorted(set(np.linspace(lo, hi, PROFILE_POINTS).tolist()) | {float(u_best[j])}):
            grid.append((j, float(v)))  # the best point itself is on every parameter's grid
    U = []
    for j, v in grid:
        u = np.array(u_best, dtype=float)
        u[j] = v
        U.append(u)
    best_u = [u.copy() for u in U]
    best_c = [math.inf] * len(U)
    for it in range(PROFILE_ITERATIONS + 1):
        F = problem.residuals_many(U)
        for k, f in enumerate(F):
            c = 0.5 * float(f @ f)
            if c < best_c[k]:
                best_c[k], best_u[k] = c, U[k].copy()
        if it == PROFILE_ITERATIONS or n == 1:
            break
        pts, meta = [], []
        for k, (j, _) in enumerate(grid):
            for i in range(n):
                if i != j:
                    h = step if U[k][i] + step <= 1.0 else -step
                    p = U[k].copy()
                    p[i] += h
                    pts.append(p)
                    meta.append((k, i, h))
        FP = problem.residuals_many(pts)
        cols = {}
        for (k, i, h), fp in zip(meta, FP):
            cols.setdefault(k, []).append((i, (fp - F[k]) / h))
        for k, (j, _) in enumerate(grid):
            idx = [i for i, _ in cols[k]]
            J = np.column_stack([c for _, c in cols[k]])
            delta = np.linalg.lstsq(J, -F[k], rcond=None)[0]
            U[k] = U[k].copy()
            U[k][idx] = np.clip(U[k][idx] + delta, 0.0, 1.0)
    out = {}
    limit = cost_best + PROFILE_DELTA_COST
    for j, p in enumerate(problem.free):
        prof = [(grid[k][1], best_c[k]) for k in range(len(grid)) if grid[k][0] == j]
        us = np.array([a for a, _ in prof])
        cs = np.array([c for _, c in prof])
        inside = cs <= limit
        k0 = int(np.argmin(np.abs(us - u_best[j])))
        lo_k, hi_k = k0, k0
        while lo_k > 0 and inside[lo_k - 1]:
            lo_k -= 1
        while hi_k < len(us) - 1 and inside[hi_k + 1]:
            hi_k += 1

        def cross(a, b):  # linear interpolation of the crossing between grid points a (in) and b (out)
            ca, cb = cs[a], cs[b]
            w = 0.0 if not math.isfinite(cb) or cb == ca else (limit - ca) / (cb - ca)
            return us[a] + min(max(w, 0.0), 1.0) * (us[b] - us[a])

        lo_open, hi_open = lo_k == 0, hi_k == len(us) - 1
        u_lo = us[0] if lo_open else cross(lo_k, lo_k - 1)
        u_hi = us[-1] if hi_open else cross(hi_k, hi_k + 1)
        k_low = int(np.argmin(cs))
        below = [p.value(us[k_low]), float(cs[k_low])] if cs[k_low] < cost_best * (1.0 - 1e-9) else None
        out[p.name] = {"lo": p.value(u_lo), "hi": p.value(u_hi), "lo_open": bool(lo_open), "hi_open": bool(hi_open),
                       "delta_cost": PROFILE_DELTA_COST,
                       "profile": [[p.value(a), c if math.isfinite(c) else None] for a, c in prof],
                       "below_best": below}
    return out


def calibrate(targets, free, base_names: dict, *, run_batch=None, starts: int = 4, seed: int = 0,
              max_evals: int = 40, t_end: float = SHORT_T_END_S, dt: float = 1e-3, step: float = 0.03,
              screen: int = 0, log=None) -> dict:
    """Fit ``free`` (:class:`FreeParameter` list) to ``targets`` from ``base_names`` (structured names).

    Returns the calibration document (``parameters``, ``targets``, ``converged``, ``warnings``,
    ``fit``).  ``run_batch`` is the run function (default :class:`CoreRuns` on all cores);
    ``max_evals`` bounds the residual evaluations of each start (each Jacobian costs one more
    per free parameter); ``screen``: Latin-hypercube points evaluated first, the best ``starts - 1``
    of them become the starts beside the base point (0: the first ``starts - 1`` points).
    """
    from scipy.optimize import least_squares

    own = run_batch is None
    run_batch = CoreRuns() if own else run_batch
    problem = Problem(targets, free, base_names, run_batch, t_end=t_end, dt=dt)
    runs: list = []
    cache = {}

    def fun(u):
        key = tuple(np.round(u, 12))
        if key not in cache:
            cache[key] = problem.residuals_many([u])[0]
        return cache[key]

    def solve(u0, h):
        return least_squares(fun, u0, jac=lambda u: _jacobian(problem, u, fun(u), h), bounds=(0.0, 1.0),
                             method="trf", x_scale=1.0, xtol=1e-3, ftol=1e-4, gtol=1e-6, max_nfev=max_evals)

    try:
        start_points, screened = _starts(problem, starts, seed, screen)
        if log and screened:
            log(f"  screened {len(screened)} Latin-hypercube points: best cost {screened[0][1]:.5g}")
        for k, u0 in enumerate(start_points):
            fit = solve(u0, step)
            runs.append({"start": u0, "fit": fit, "stage": "start"})
            if log:
                log(f"  start {k + 1}/{starts}: cost {fit.cost:.5g} after {fit.nfev} evaluations ({fit.message})")
        # polish: the best point again with a finer difference step (the peaks are rough in the
        # parameters: the coarse step sees through the roughness, the fine one finishes the fit)
        best = min(runs, key=lambda r: r["fit"].cost)
        fit = solve(np.clip(best["fit"].x, 0.0, 1.0), step / POLISH_FACTOR)
        runs.append({"start": np.clip(best["fit"].x, 0.0, 1.0), "fit": fit, "stage": "polish"})
        if log:
            log(f"  polish (step {step / POLISH_FACTOR:.3g}): cost {fit.cost:.5g} after {fit.nfev} evaluations ({fit.message})")
        best = min(runs, key=lambda r: r["fit"].cost)
        fit = best["fit"]
        u = np.clip(fit.x, 0.0, 1.0)
        values, msg = problem.model_values([u])[0]
        f_best = problem.residual_vector(values)
        J = _jacobian(problem, u, f_best, step)
        unc, _ = _uncertainty(problem, u, J)
        width = [min(0.5, max(0.1, 3.0 * un["sigma_u"])) if math.isfinite(un["sigma_u"]) else 0.5 for un in unc]
        if log:
            log(f"  profile-likelihood intervals: {PROFILE_POINTS} points per parameter")
        intervals = profile_intervals(problem, u, 0.5 * float(f_best @ f_best), width, step)
    finally:
        if own:
            run_batch.close()
    doc = _document(problem, runs, best, u, values, msg, J, starts, seed, max_evals, step)
    doc["minima"] = minima(problem, runs)
    for name, iv in intervals.items():
        doc["parameters"][name]["interval"] = iv
        if iv["lo_open"] or iv["hi_open"]:
            side = " and ".join(s for s, o in (("below", iv["lo_open"]), ("above", iv["hi_open"])) if o)
            doc["warnings"].append(f"{name}: the profiled cost stays within {PROFILE_DELTA_COST:g} of the best "
                                   f"{side} the profiled range: the targets bound it only loosely there")
        if iv["below_best"] is not None:
            v, c = iv["below_best"]
            doc["warnings"].append(f"{name}: its profile reaches cost {c:.5g} at {name} = {v:.6g} (the other free "
                                   f"parameters re-fitted), below the best {doc['fit']['cost']:.5g}: the best is a "
                                   f"local minimum; a fit started there (--set {name}={v:.6g}) may end lower")
    doc["fit"]["screened"] = {"points": len(screened), "best_costs": [c for _, c in screened[:8]]}
    doc["fit"]["interval"] = ("profile likelihood: each parameter on a grid of "
                              f"{PROFILE_POINTS} values, the others re-fitted by {PROFILE_ITERATIONS} Gauss-Newton "
                              f"steps, the interval where the cost stays within {PROFILE_DELTA_COST:g} of the best "
                              "(one sigma for one parameter)")
    return doc


def _document(problem, runs, best, u, values, msg, J, starts, seed, max_evals, step) -> dict:
    fit = best["fit"]
    unc, _ = _uncertainty(problem, u, J)
    names = problem.names_at(u)
    warnings = []
    params = {}
    for p, uj, un, u0 in zip(problem.free, u, unc, best["start"]):
        entry = {"value": names[p.name], "uncertainty": un["uncertainty"], "unit": p.unit, "bounds": [p.lo, p.hi],
                 "scale": "log" if p.log else "linear", "start": p.value(u0), "determined": un["determined"]}
        if names[p.name] != p.value(uj):
            entry["fitted_unclamped"] = p.value(uj)
            warnings.append(f"{p.name} is capped at {names[p.name]:.6g} at the best point (mu_0 = stribeck_ratio * mu "
                            f"may not exceed mu_s = {names['contact.mu_s']:.6g}); the fit's {p.value(uj):.6g} acts as the cap")
        at = "lower" if uj <= 1e-6 else ("upper" if uj >= 1 - 1e-6 else None)
        if at:
            entry["at_bound"] = at
            warnings.append(f"{p.name} ended on its {at} bound ({p.value(uj):.6g} {p.unit}): the targets pull it "
                            "further; widen --free {0}=LO:HI within its range to see how far".format(p.name))
        if not un["moves_targets"]:
            entry["warning"] = f"{p.name} moves no target at this point: the targets do not determine it"
        elif not un["determined"]:
            entry["warning"] = (f"{p.name} is not determined by the targets: its one-sigma interval "
                                f"(+-{un['uncertainty']:.3g} {p.unit}) spans more than half its bounds")
        if "warning" in entry:
            warnings.append(entry["warning"])
        params[p.name] = entry
    if names["contact.stribeck_ratio"] != problem.base.get("contact.stribeck_ratio") and \
            all(p.name != "contact.stribeck_ratio" for p in problem.free):
        warnings.append(f"contact.stribeck_ratio was lowered to {names['contact.stribeck_ratio']:.6g} so that "
                        "mu_0 = stribeck_ratio * mu <= mu_s")
    rows = []
    res = problem.residual_vector(values)
    pos = 0
    for i, t in enumerate(problem.targets):
        n = 1 if t.trace is None else _trace_len(t)
        block = res[pos:pos + n]
        pos += n
        if t.trace is None:
            rows.append({"quantity": t.quantity, "direction": t.direction, "target": t.value,
                         "model": None if values is None else values[i], "residual": float(block[0]),
                         "weight": t.weight, "source": t.source, "unit": QUANTITIES[t.quantity].unit})
        else:
            rows.append({"quantity": t.quantity, "direction": t.direction, "target": t.trace.path,
                         "model": None if values is None else float(np.sqrt(np.sum(np.asarray(values[i]) ** 2))),
                         "residual": float(np.sqrt(np.sum(block ** 2))), "weight": t.weight, "source": t.source,
                         "model_is": "rms of the unweighted residual block (time: NRMSE; spectrum: rms log10 ratio)"})
    m, n = res.size, len(problem.free)
    converged = bool(fit.status > 0) and values is not None
    if values is None:
        warnings.append(f"the best point's run failed: {msg}")
    if not converged:
        warnings.append(f"the fit did not converge ({fit.message}); the best point is written")
    return {
        "converged": converged,
        "parameters": params,
        "targets": rows,
        "warnings": warnings,
        "fit": {
            "cost": float(0.5 * res @ res),
            "chi2_per_dof": float(res @ res / (m - n)) if m > n else None,
            "residuals": int(m),
            "method": "scipy.optimize.least_squares(method='trf', bounds) on u in [0, 1] per parameter, "
                      f"forward-difference Jacobian (step {step} in u, one batch)",
            "uncertainty": "one sigma from (J^T J)^-1 at the best point, weights read as inverse tolerances",
            "starts": [{"stage": r["stage"], "start": {p.name: p.value(a) for p, a in zip(problem.free, r["start"])},
                        "end": {p.name: p.value(a) for p, a in zip(problem.free, np.clip(r["fit"].x, 0, 1))},
                        "cost": float(r["fit"].cost), "status": int(r["fit"].status), "message": r["fit"].message,
                        "evaluations": int(r["fit"].nfev),
                        "jacobians": int(r["fit"].njev) if r["fit"].njev is not None else None}
                       for r in runs],
            "seed": seed, "n_starts": starts, "max_evals_per_start": max_evals,
            "t_end_s": problem.t_end, "dt_s": problem.dt, "shaper": problem.shaper,
            "model_evaluations": problem.n_evals, "failed_evaluations": problem.n_failed,
            "best_parameters": names,
        },
    }


# -- confirmation through the FMUs ---------------------------------------------------------------------
#: The FMUs confirm the in-process point when every target agrees within this (relative for a
#: magnitude, absolute for a change): the same core, bundled; measured differences 1e-12 to 1e-9 on
#: the peaks and up to 6e-6 on a spectral change (the streaming shaper's rounding differs by ulps).
CONFIRM_TOL = 1e-4


class FmuRuns:
    """``run_batch`` through the two FMUs (``scenarios.master.CoSimulation``), one run after another;
    a run whose co-simulation fails becomes a failed result."""

    def __init__(self, wiper_fmu, shaper_fmu, keep=None):
        from .master import CoSimulation

        self.cosim = CoSimulation(wiper_fmu, shaper_fmu)
        self.keep = keep

    def __call__(self, specs) -> list:
        from .master import CoSimError
        from .spec import RunResult

        out = []
        for s in specs:
            try:
                r = self.cosim.run(s)
            except CoSimError as exc:
                r = RunResult.failed(s, str(exc))
            out.append(r)
        return out

    def close(self) -> None:
        self.cosim.close()


def confirm(doc: dict, targets, free, base_names: dict, fmu_run_batch, *, in_process_batch=None,
            full_t_end: float = 20.0) -> dict:
    """Run the calibrated point through the FMUs: the same short runs (every target quantity, against
    the in-process values of ``doc``) and the paper's full run (``full_t_end`` s, unshaped and ZV:
    the paper study's metrics, whole-record spectral peak).  Returns the ``confirmation`` section."""
    u = [p.u(doc["parameters"][p.name]["value"]) for p in free]
    problem = Problem(targets, free, base_names, fmu_run_batch, t_end=doc["fit"]["t_end_s"], dt=doc["fit"]["dt_s"])
    values, msg = problem.model_values([u])[0]
    rows = []
    worst = 0.0
    for t, row, v in zip(problem.targets, doc["targets"], values or [None] * len(problem.targets)):
        if t.trace is not None:
            v = None if v is None else float(np.sqrt(np.sum(np.asarray(v) ** 2)))
        ref = row["model"]
        # magnitudes: relative difference; changes and traces (fractions, near 0): absolute
        diff = None if (v is None or ref is None) else (
            abs(v - ref) / max(abs(ref), 1e-300) if t.kind == "magnitude" else abs(v - ref))
        worst = max(worst, diff or 0.0)
        rows.append({"quantity": t.quantity, "direction": t.direction, "in_process": ref, "fmu": v,
                     "difference": diff, "difference_is": "relative" if t.kind == "magnitude" else "absolute"})
    names = problem.names_at(u)
    full = {}
    specs = [make_spec(names, s, t_end=full_t_end, dt=problem.dt, name=f"confirm[{s},{full_t_end:g} s]")
             for s in ("none", problem.shaper)]
    results = fmu_run_batch(specs)
    if all(r.success for r in results):
        m0, m1 = (r.metrics for r in results)
        for d in ("x", "y"):
            p0, p1 = m0["noise"][d]["peak_abs_accel"], m1["noise"][d]["peak_abs_accel"]
            s0 = m0["vibration"][d]["spectral_peak_amplitude_m"]
            s1 = m1["vibration"][d]["spectral_peak_amplitude_m"]
            full[d] = {"peak_acceleration": p0, "peak_acceleration_shaped": p1,
                       "peak_acceleration_change": p1 / p0 - 1.0, "spectral_peak_change": s1 / s0 - 1.0,
                       "spectral_peak_frequency": m0["vibration"][d]["spectral_peak_frequency_hz"],
                       "jumps": m0["jump"]["count"], "jumps_shaped": m1["jump"]["count"]}
    else:
        full["error"] = "; ".join(r.message for r in results if not r.success)
    return {"backend": "fmu (scenarios.master.CoSimulation)", "short_runs": rows,
            "max_difference": worst if values is not None else None,
            "tolerance": CONFIRM_TOL,
            "error": msg or None,
            "full_run": {"t_end_s": full_t_end, "metrics": "the paper study's (scenarios.metrics.run_metrics: "
                         "whole-run peaks, whole-record spectral peak)", **full}}


# -- the command ----------------------------------------------------------------------------------------
def load_targets(target: str) -> list:
    """``"paper"`` (:func:`paper_targets`) or a target CSV file (:func:`read_targets`)."""
    return paper_targets() if target == "paper" else read_targets(target)


def run_calibration(target: str, *, free: str | None = None, sets=(), out_dir=None, starts: int = 4, seed: int = 0,
                    max_evals: int = 40, t_end: float = SHORT_T_END_S, screen: int = 32, workers: int | None = None,
                    fmu_dir=None, command: str = "", log=None) -> dict:
    """Everything ``wiper-cosim calibrate`` does but argparse: check all input first (targets, free
    parameters, ``sets`` = ``(name, value)`` pairs on the defaults), fit, confirm the best point through
    the FMUs in ``fmu_dir`` (None: not confirmed), write ``out_dir/calibration.json``; returns the document."""
    from wiper_model import WiperParameters

    from . import io as rio

    base = WiperParameters.from_names(dict(sets))
    targets = load_targets(target)
    free_text = free if free else default_free(base.drive_model)
    params = parse_free(free_text, base.drive_model)
    if len(params) >= len(targets):
        raise CalibrationError(
            f"--free names {len(params)} parameters for {len(targets)} targets ({target}): a fit needs fewer free "
            f"parameters than targets, or the targets cannot tell them apart; free at most {len(targets) - 1}")
    if not t_end >= 3.0:
        raise CalibrationError(f"--t-end {t_end!r} is not allowed: must be >= 3 s (the first stroke and one "
                               "whole command period, over which the spectral peak is taken)")
    for n, v, lo in (("starts", starts, 1), ("max-evals", max_evals, 1), ("screen", screen, 0)):
        if not (isinstance(v, int) and v >= lo):
            raise CalibrationError(f"--{n} {v!r} is not allowed: must be an integer >= {lo}")
    base_names = base.to_names()
    if log:
        log(f"calibrate: {len(targets)} targets ({target}), free {', '.join(p.name for p in params)}, "
            f"{starts} start(s), seed {seed}, {t_end:g} s runs")
    with CoreRuns(workers) as runs:
        doc = calibrate(targets, params, base_names, run_batch=runs, starts=starts, seed=seed,
                        max_evals=max_evals, t_end=t_end, screen=screen, log=log)
    doc["fit"]["target"] = target
    doc["fit"]["free"] = free_text
    doc["fit"]["set"] = {k: v for k, v in dict(sets).items()}
    doc["fit"]["command"] = command
    if fmu_dir is not None:
        from .fmus import command_fmus

        fmus = command_fmus(fmu_dir, log=log)
        if log:
            log("confirming the best point through the FMUs ...")
        fr = FmuRuns(fmus["wiper"], fmus["shaper"])
        try:
            doc["confirmation"] = confirm(doc, targets, params, base_names, fr)
        finally:
            fr.close()
        worst = doc["confirmation"]["max_difference"]
        if worst is None or worst > CONFIRM_TOL:
            doc["warnings"].append(f"the FMUs do not reproduce the in-process values at the best point "
                                   f"(largest difference {worst}, tolerance {CONFIRM_TOL:g})")
    if out_dir is not None:
        rio.write_json(Path(out_dir) / "calibration.json", doc)
    return doc
