"""The paper study's tables and report as pure functions: run results in, rows and markdown out.

Nothing here runs, reads or writes: :mod:`scenarios.paper` runs the study, reads the paper's
reference CSVs, draws and saves the figures and writes what these functions return.

The report follows DESIGN.md's rules for scientific claims: what contradicts the paper comes
first; the claims table has one row per claim of the paper, graded ``yes`` / ``partly`` / ``no``
or ``structural`` (an agreement that follows from the model's structure, not counted as
reproduced); and a "why" that names a cause cites the counterfactual runs of the study that show
it (:func:`claims_rows` returns them in ``evidence``, and its numbers are in the text).
"""
from __future__ import annotations

import math
import platform
from pathlib import Path

import numpy as np

__all__ = [
    "table2_rows",
    "claims_rows",
    "counterfactual_rows",
    "parametric_rows",
    "drive_transmission",
    "stroke_spectra",
    "grade_value",
    "grade_change",
    "report_markdown",
    "GRADES",
]

#: The grades of the claims table, best first.
GRADES = ("yes", "partly", "no", "structural")

#: A change with shaping smaller than this (percent) is "no effect".
NO_EFFECT_PCT = 2.0
#: A counterfactual "shows the benefit" when ZV reduces the quantity by at least this (percent).
BENEFIT_PCT = 5.0


def _num(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return None


def _pct(new, old):
    if new is None or old in (None, 0):
        return None
    return 100.0 * (new - old) / old


def _fmt(v, spec=".4g"):
    if v is None:
        return "-"
    if isinstance(v, str):
        return v
    return format(v, spec)


def _pf(v):
    """A percent change as text (``+1.2 %``; ``-`` when unknown)."""
    return "-" if v is None else f"{v:+.1f} %"


# -- metric access ------------------------------------------------------------------------------
def _peak(res, d):
    return res.metrics["noise"][d]["peak_abs_accel"]


def _spec_amp(res, d):
    return res.metrics["vibration"][d]["spectral_peak_amplitude_m"]


def _spec_f(res, d):
    return res.metrics["vibration"][d]["spectral_peak_frequency_hz"]


def _resid(res, d):
    return res.metrics["vibration"][d]["residual_mean_m"]


def _quantity(kind):
    """(metric getter, unit text, scale) for ``kind`` "noise" (peak |a|) or "vibration" (spectral peak)."""
    if kind == "noise":
        return _peak, "m/s^2", 1.0
    return _spec_amp, "mm", 1e3


# -- grades -------------------------------------------------------------------------------------
def grade_value(ours, paper) -> str:
    """``yes`` within 25 % of the paper's value, ``partly`` within a factor 2, else ``no``."""
    if ours is None or paper in (None, 0):
        return "no"
    r = ours / paper
    if 0.8 <= r <= 1.25:
        return "yes"
    if 0.5 <= r <= 2.0:
        return "partly"
    return "no"


def grade_change(ours_pct, paper_pct) -> str:
    """A change with shaping against the paper's: ``yes`` with the same sign and between half
    and twice its size, ``partly`` with the same sign and at least :data:`NO_EFFECT_PCT`, else ``no``."""
    if ours_pct is None or paper_pct is None or abs(ours_pct) < NO_EFFECT_PCT:
        return "no"
    if (ours_pct > 0) != (paper_pct > 0):
        return "no"
    r = ours_pct / paper_pct
    return "yes" if 0.5 <= r <= 2.0 else "partly"


def _worst(*grades):
    return max(grades, key=GRADES.index)


# -- measured facts -----------------------------------------------------------------------------
def drive_transmission(res, f_hz) -> tuple:
    """``(gain, f_line)``: the drive's measured transmission ``|V_B| / |v_cmd|`` at the command's
    spectral line nearest ``f_hz`` (whole run, Hann window: a rectangular window's leakage from
    the run's start and end would swamp a gain of 1e-3; ``drive.v`` over ``command.u``)."""
    c = res.columns
    t = c["time"]
    w = np.hanning(t.size)
    f = np.fft.rfftfreq(t.size, float(t[1] - t[0]))
    u = np.abs(np.fft.rfft((c["command.u"] - np.mean(c["command.u"])) * w))
    v = np.abs(np.fft.rfft((c["drive.v"] - np.mean(c["drive.v"])) * w))
    # the command's own line near f_hz: the largest within one command harmonic spacing
    # (a square command of period 2 stroke_s has lines every 1/stroke_s Hz)
    near = np.flatnonzero(np.abs(f - f_hz) <= 1.0 / res.spec.stroke_s)
    if near.size == 0 or u[near].max() <= 0.0:
        return None, None
    k = near[np.argmax(u[near])]
    return float(v[k] / u[k]), float(f[k])


def stroke_spectra(res, direction, band_hz=(50.0, 250.0)) -> dict:
    """The vibration of each stroke direction on its own: ``{+1 | -1: {"f_hz", "amp_m", "n",
    "slip_sign"}}`` (the whole strokes after the first reversal, by the sign of the command; the
    Hann-windowed amplitude spectrum of the high-passed displacement over each stroke, averaged
    over the strokes of that direction, and its largest line in ``band_hz``; ``slip_sign``: the
    sign of the lip's slip velocity in those strokes)."""
    from . import metrics as M

    c = res.columns
    t = c["time"]
    hp = M.highpass(t, M.displacement(c, direction), res.spec.residual_highpass_hz)
    rev = list(res.spec.reversal_times())
    dt = float(t[1] - t[0])
    if rev and t[-1] - rev[-1] >= res.spec.stroke_s - 0.5 * dt:   # the last stroke, if whole
        rev.append(rev[-1] + res.spec.stroke_s)
    per = {}
    for a, b in zip(rev, rev[1:]):
        sel = (t >= a) & (t < b)
        seg = hp[sel]
        if seg.size < 16:
            continue
        w = np.hanning(seg.size)
        amp = np.abs(np.fft.rfft(seg * w)) * 2.0 / w.sum()
        f = np.fft.rfftfreq(seg.size, dt)
        sign = int(np.sign(np.median(c["command.u"][sel])))
        slip = sel & (c["contact.mode"] == 1)
        ss = int(np.sign(np.median(c["contact.v_slip"][slip]))) if np.any(slip) else 0
        per.setdefault(sign, []).append((f, amp, ss))
    out = {}
    for sign, lst in per.items():
        n = min(len(x[0]) for x in lst)
        f = lst[0][0][:n]
        amp = np.mean([x[1][:n] for x in lst], axis=0)
        sel = np.flatnonzero((f >= band_hz[0]) & (f <= band_hz[1]))
        if sel.size == 0:
            continue
        k = sel[np.argmax(amp[sel])]
        signs = {x[2] for x in lst}
        out[sign] = {"f_hz": float(f[k]), "amp_m": float(amp[k]), "n": len(lst),
                     "slip_sign": signs.pop() if len(signs) == 1 else 0}
    return out


# -- Table 2 ----------------------------------------------------------------------------------
def table2_rows(paper_rows, without, with_) -> list:
    """The paper's Table 2 quantities with ours beside them (``without``/``with_``: run results)."""
    def ours(res, quantity, d):
        m = res.metrics
        if quantity == "peak_acceleration":
            return m["noise"][d]["peak_abs_accel"], "m/s^2"
        if quantity == "spectral_peak_amplitude":
            return m["vibration"][d]["spectral_peak_amplitude_m"] * 1e3, "mm"
        if quantity == "spectral_peak_frequency":
            return m["vibration"][d]["spectral_peak_frequency_hz"], "Hz"
        if quantity == "jump_time":
            return m["jump"]["first_time_s"], "s"
        raise KeyError(quantity)

    rows = []
    for pr in paper_rows:
        q, d = pr["quantity"], pr["direction"]
        ow, unit = ours(without, q, d)
        os_, _ = ours(with_, q, d)
        pw, ps = _num(pr["without_shaping"]), _num(pr["with_shaping"])
        rows.append({
            "quantity": q, "direction": d,
            "paper_without_shaping": pw, "paper_with_shaping": ps, "paper_unit": pr["unit"],
            "ours_without_shaping": ow, "ours_with_shaping": os_, "ours_unit": unit,
            "paper_change_pct": _pct(ps, pw), "ours_change_pct": _pct(os_, ow),
            "source": pr["source"],
        })
    extra = []
    for d in ("x", "y"):
        extra.append(("residual_vibration", d, "mm",
                      lambda r, d=d: (r.metrics["vibration"][d]["residual_mean_m"] or 0.0) * 1e3))
    extra += [
        ("stick_to_slip_transitions", "x", "-", lambda r: r.metrics["stick_slip"]["stick_to_slip"]),
        ("stick_time_fraction", "x", "-", lambda r: r.metrics["stick_slip"]["stick_fraction"]),
        ("jump_count", "y", "-", lambda r: r.metrics["jump"]["count"]),
    ]
    for q, d, unit, f in extra:
        ow, os_ = f(without), f(with_)
        rows.append({
            "quantity": q, "direction": d, "paper_without_shaping": None, "paper_with_shaping": None,
            "paper_unit": "", "ours_without_shaping": ow, "ours_with_shaping": os_, "ours_unit": unit,
            "paper_change_pct": None, "ours_change_pct": _pct(os_, ow),
            "source": "this model only (not in the paper's Table 2)",
        })
    return rows




def _identified_text(single) -> str:
    res = single.get("shaped_zv_identified")
    if res is None:
        return ""
    info = dict(res.spec.shaper.tuning_info)
    w = info.get("window_s", [None, None])
    return (f"The free decay after the first break-away ({w[0]:.4g}-{w[1]:.4g} s), identified by `shaper.identify` for the "
            f"`shaped_zv_identified` run, rings at {info['f_damped_hz']:.4g} Hz with zeta = {info['zeta']:.3g}. ")



def _jump_study_text(study_rows, scen) -> str:
    parts = []
    for name in study_rows:
        param = scen[name].sweep["parameter"]
        jumped = sorted({r[param] for r in study_rows[name] if r["jumps"]})
        if jumped:
            parts.append(f"in the {name} study the blade lifts off at {param} = " + ", ".join(f"{v:g}" for v in jumped))
    if not parts:
        return ("With the default drive no run of the three parametric studies lifts off (down to "
                f"{min(scen['arm_force'].sweep['values']):g} N of arm force): here the jump needs the abrupt, ideal-drive reversal.")
    return "With the default drive, " + "; ".join(parts) + "."



def _family_table(single) -> list:
    rows = ["| drive | shaper | tuning | f (Hz) | duration (ms) | peak a_x | peak a_y | residual x (mm) | residual y (mm) | jumps |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in single.values():
        sh = r.spec.shaper
        m = r.metrics
        drive = dict(r.spec.parameters).get("drive.model")
        rows.append(
            f"| {drive} | {sh.method} | {sh.tuning if sh.shaped else '-'} | {_fmt(sh.f_hz) if sh.shaped else '-'} | "
            f"{sh.duration * 1e3:.3g} | {m['noise']['x']['peak_abs_accel']:.4g} | {m['noise']['y']['peak_abs_accel']:.4g} | "
            f"{_fmt((m['vibration']['x']['residual_mean_m'] or 0) * 1e3)} | {_fmt((m['vibration']['y']['residual_mean_m'] or 0) * 1e3)} | "
            f"{m['jump']['count']} |"
        )
    return rows



def _trend(rows, param, key, method):
    sel = sorted((r[param], r[key]) for r in rows if r["method"] == method and r[key] is not None)
    if len(sel) < 2:
        return "n/a", None, None
    lo, hi = sel[0][1], sel[-1][1]
    ys = [y for _, y in sel]
    if max(ys) == min(ys):
        return "stays constant", lo, hi
    inc = all(b >= a for a, b in zip(ys, ys[1:]))
    dec = all(b <= a for a, b in zip(ys, ys[1:]))
    word = "rises monotonically" if inc else "falls monotonically" if dec else ("rises overall" if hi > lo else "falls overall")
    return word, lo, hi





# -- counterfactual runs ------------------------------------------------------------------------
def counterfactual_rows(runs, cf_defs) -> list:
    """One row per counterfactual run (``cf_defs``: :func:`scenarios.paper.counterfactuals`):
    its name, the scenario it changes, the change, and its headline metrics."""
    rows = []
    for name, base, change, what in cf_defs:
        r = runs[name]
        m = r.metrics
        row = {"name": name, "base": base, "change": " ".join(f"{k}={v}" for k, v in change.items()),
               "what": what, "shaper": r.spec.shaper.method}
        for d in ("x", "y"):
            row[f"peak_accel_{d}"] = m["noise"][d]["peak_abs_accel"]
        for d in ("x", "y"):
            row[f"spectral_peak_{d}_mm"] = m["vibration"][d]["spectral_peak_amplitude_m"] * 1e3
            row[f"spectral_peak_{d}_hz"] = m["vibration"][d]["spectral_peak_frequency_hz"]
        for d in ("x", "y"):
            row[f"residual_{d}_mm"] = (m["vibration"][d]["residual_mean_m"] or 0.0) * 1e3
        row["stick_to_slip"] = m["stick_slip"]["stick_to_slip"]
        row["jumps"] = m["jump"]["count"]
        rows.append(row)
    return rows


def _cf_names(cf_defs) -> dict:
    """The counterfactual runs by role (see :func:`scenarios.paper.counterfactuals`)."""
    keys = ("lip", "lip_zv", "ideal_lip", "ideal_lip_zv", "brk", "brk_zv")
    out = {k: d[0] for k, d in zip(keys, cf_defs)}
    out["lip_text"] = cf_defs[0][3]
    out["brk_text"] = cf_defs[4][3]
    out["angles"] = {d[2]["contact.angle"]: d[0] for d in cf_defs[len(keys):] if "contact.angle" in d[2]}
    return out


def _flip_count(res) -> int:
    """The lip's flips over a run (its turnovers; sampled at the communication points)."""
    return res.metrics["stick_slip"]["flips"]


def _angle_why(runs, cf, p, nominal):
    """What the contact angle does with the other lip model: the counterfactual runs at the paper's ends
    against ``cf['lip']`` (the baseline angle). Returns ``(text, evidence)``; empty without them."""
    if not cf.get("angles"):
        return "", ()
    ref = runs[cf["lip"]]
    bits = []
    for a, name in sorted(cf["angles"].items()):
        r = runs[name]
        n = _flip_count(r)
        bits.append(f"{a:g} deg: noise {_pf(_pct(_peak(r, 'x'), _peak(ref, 'x')))} / {_pf(_pct(_peak(r, 'y'), _peak(ref, 'y')))}, "
                    f"{n} flip{'s' if n != 1 else ''} (`{name}`)")
    text = (f". With {cf['lip_text']}, against {nominal:g} deg (`{cf['lip']}`, {_flip_count(ref)} flips): " + "; ".join(bits) + ".")
    if p.lip_model != "flip":
        text += (" With the lip fixed (the defaults) the angle enters only through the preloads; with the flip it "
                 "sets the lip's geometry, and the lip turns over only where the held tip can carry the lean at its "
                 f"stop's onset, tan(angle - blade.stop_soft) < mu_s (here angles below "
                 f"{math.degrees(math.atan(p.mu_s)) + p.stop_soft_deg:.1f} deg), or the tip slips and the lip is "
                 "dragged instead.")
    return text, (cf["lip"], *cf["angles"].values())


def _shaping_candidates(cf, lip_default) -> list:
    """``(what is changed, the cause it tests, unshaped run, ZV run)`` for each pair of runs that
    tests a cause of "ZV does nothing here"."""
    lip_cause = "the lip's flip" if lip_default == "flip" else "the fixed lip"
    return [
        ("the ideal drive", "the default drive", "ideal_baseline", "ideal_zv"),
        (f"the ideal drive and {cf['lip_text']}", f"the default drive together with {lip_cause}",
         cf["ideal_lip"], cf["ideal_lip_zv"]),
        (cf["lip_text"], lip_cause, cf["lip"], cf["lip_zv"]),
        (cf["brk_text"].split(" (")[0], "the break-away", cf["brk"], cf["brk_zv"]),
    ]


def _shaping_why(runs, get, d, ours_pct, paper_pct, cf, lip_default, f_hz, unit, scale, paper_level=None):
    """The "why" of a shaping-effect row: ZV's effect with each candidate cause changed, and the
    conclusion those numbers allow. Returns ``(text, evidence run names, names a cause)``."""
    cands = _shaping_candidates(cf, lip_default)
    parts, shows, evidence = [], [], ["baseline", "shaped_zv"]
    for label, cause, a, b in cands:
        pct = _pct(get(runs[b], d), get(runs[a], d))
        evidence += [a, b]
        parts.append(f"{label} {_pf(pct)} (`{a}` -> `{b}`)")
        if pct is not None and pct <= -BENEFIT_PCT and (ours_pct is None or pct <= ours_pct - BENEFIT_PCT):
            shows.append((label, cause, a, b, pct))
    text = "ZV's effect with one thing changed: " + "; ".join(parts) + ". "
    reproduced = grade_change(ours_pct, paper_pct) != "no"
    causal = False
    if reproduced:
        text += "ZV reduces it with the defaults too."
    elif not shows:
        text += "None of these runs shows the paper's reduction: its cause is not found in this study."
    else:
        single = [s for s in shows if s[0] != cands[1][0]]
        chosen = single or shows
        text += ("A reduction appears with " + " and with ".join(s[0] for s in chosen) + ", so "
                 + " and ".join(s[1] for s in chosen) + (" is" if len(chosen) == 1 else " are")
                 + " why the defaults show none")
        causal = True
        if any(s[2] in ("ideal_baseline", cf["ideal_lip"]) for s in chosen):
            g, fl = drive_transmission(runs["baseline"], f_hz)
            if g is not None:
                text += (f" (the default drive passes {g:.2g} of the command at {fl:.4g} Hz, measured: "
                         f"drive.v over command.u, so a shaper at {f_hz:.4g} Hz has little to cancel)")
            if paper_level:
                ib = get(runs[chosen[0][2]], d) * scale
                text += (f"; but with the ideal drive the unshaped level is {ib:.3g} {unit}, "
                         f"{ib / paper_level:.2g}x the paper's")
        text += "."
    return text, tuple(dict.fromkeys(evidence)), causal


def _magnitude_why(runs, d, paper, cf, lip_default):
    ours = _peak(runs["baseline"], d)
    vl = _peak(runs[cf["lip"]], d)
    vi = _peak(runs["ideal_baseline"], d)
    text = (f"{ours / paper:.2g}x the paper. With {cf['lip_text']} (`{cf['lip']}`): {vl:.3g} m/s^2 "
            f"({vl / paper:.2g}x); with the ideal drive (`ideal_baseline`): {vi:.3g} m/s^2 ({vi / paper:.2g}x).")
    causal = False
    if grade_value(ours, paper) != "yes":
        lip_cause = "the lip's flip" if lip_default == "flip" else "the fixed lip"
        if abs(math.log(vl / paper)) <= 0.5 * abs(math.log(ours / paper)):
            causal = True
            text += f" {lip_cause[0].upper() + lip_cause[1:]} is most of the difference"
            text += (f"; the rest ({vl / paper:.2g}x without it) is not explained by a run of this study."
                     if grade_value(vl, paper) != "yes" else ".")
        else:
            text += " Neither explains the difference."
    return text, ("baseline", cf["lip"], "ideal_baseline"), causal


def _u(unit) -> str:
    """`` unit`` for a value's unit, nothing for a dimensionless one."""
    return "" if unit in ("-", "1", "") else f" {unit}"


def _row(claim, source, paper, ours, reproduced, why, evidence=(), causal=False, dist=None):
    if reproduced not in GRADES:
        raise ValueError(f"reproduced = {reproduced!r} is not allowed: must be one of {', '.join(GRADES)}")
    d = dist or {}
    return {"claim": claim, "source": source, "paper": paper, "ours": ours,
            "ours_median": d.get("median"), "ours_p05": d.get("p05"), "ours_p95": d.get("p95"),
            "reproduced": reproduced, "why": why, "evidence": tuple(evidence), "causal": bool(causal)}


def _interval(dist):
    """``(p05, median, p95)`` of an ensemble summary, or None without one."""
    if not dist or dist.get("median") is None:
        return None
    return dist["p05"], dist["median"], dist["p95"]


def _interval_text(dist, fmt=".3g", unit="") -> str:
    """`` (median M [P05, P95] over N perturbed runs)`` of an ensemble summary."""
    iv = _interval(dist)
    if iv is None:
        return ""
    u = f" {unit}" if unit else ""
    return (f" (median {iv[1]:{fmt}}{u}, 90 % of {dist['n']} perturbed runs in [{iv[0]:{fmt}}, {iv[2]:{fmt}}]{u})")


def _scaled(dist, scale):
    """An ensemble summary in the report's unit (None stays None)."""
    if not dist or dist.get("median") is None:
        return dist
    return {**dist, **{k: dist[k] * scale for k in ("median", "p05", "p95")}}


def _spread_text(nominal_grade, grade) -> str:
    """What the ensemble did to a claim's grade (nothing when it kept it)."""
    if grade == nominal_grade:
        return ""
    return (f" The nominal run alone grades `{nominal_grade}`; over the perturbed runs (drive reversal, static "
            f"friction and damping each within 2 %) the interval does not support more than `{grade}`.")


# -- the paper's parametric statements ----------------------------------------------------------
#: The paper's statements about each study (section 3.4): noise falls at the named values, and
#: (arm force, friction) vibration rises at them.
PARAMETRIC_CLAIMS = {
    "arm_force": ("reduce unwanted noise; unwanted vibration is increased at the same values", True),
    "friction_coefficient": ("reduce the unwanted noise but slightly increase the unwanted vibration", True),
    "contact_angle": ("the effectiveness range (read: noise reduced at its ends)", False),
}


def _study_value(rows, param, value, method="none"):
    for r in rows:
        if r.get("method") == method and r.get(param) is not None and abs(r[param] - value) <= 1e-9 * max(1.0, abs(value)):
            return r
    return None


def parametric_rows(study_rows, scen, param_rows, studies) -> list:
    """Each value the paper names in section 3.4 against the study's nominal value (unshaped):
    the change in noise (peak |a|) and vibration (spectral peak), x and y, and ZV's effect there."""
    out = []
    for name, pkey, unit, *_ in studies:
        pr = param_rows.get(pkey, {})
        nominal = _num(pr.get("nominal"))
        values = [float(v) for v in (pr.get("values_highlighted") or "").split(";") if v.strip()]
        rows = study_rows[name]
        param = scen[name].sweep["parameter"]
        ref = _study_value(rows, param, nominal) if nominal is not None else None
        for v in values:
            r = _study_value(rows, param, v)
            rz = _study_value(rows, param, v, "zv")
            row = {"study": name, "paper_key": pkey, "parameter": param, "value": v, "unit": unit, "nominal": nominal}
            for key, out_key in (("peak_accel_x", "noise_x"), ("peak_accel_y", "noise_y"),
                                 ("spectral_peak_x_m", "vibration_x"), ("spectral_peak_y_m", "vibration_y")):
                a = r.get(key) if r else None
                row[out_key] = a
                row[f"{out_key}_pct"] = _pct(a, ref.get(key)) if (ref and a is not None) else None
                row[f"{out_key}_zv_pct"] = _pct(rz.get(key), a) if (rz and a is not None and rz.get(key) is not None) else None
            out.append(row)
    return out


def _parametric_grade(prow, vibration_claimed):
    checks = [prow["noise_x_pct"], prow["noise_y_pct"]]
    want = [lambda p: p < 0, lambda p: p < 0]
    if vibration_claimed:
        checks += [prow["vibration_x_pct"], prow["vibration_y_pct"]]
        want += [lambda p: p > 0, lambda p: p > 0]
    if any(c is None for c in checks):
        return "no", None
    ok = [w(c) for w, c in zip(want, checks)]
    return ("yes" if all(ok) else "partly" if any(ok) else "no"), ok


def _parametric_text(prow, ok, vibration_claimed):
    if ok is None:
        return "not measured: a run at this value or at the nominal one failed"
    bits = [f"noise {d} {'falls' if o else 'rises'} ({_pf(prow[k])})"
            for d, k, o in (("x", "noise_x_pct", ok[0]), ("y", "noise_y_pct", ok[1]))]
    if vibration_claimed:
        bits += [f"vibration {d} {'rises' if o else 'falls'} ({_pf(prow[k])})"
                 for d, k, o in (("x", "vibration_x_pct", ok[2]), ("y", "vibration_y_pct", ok[3]))]
    against = f"against {prow['nominal']:g}{_u(prow['unit'])}, unshaped"
    wrong = [b for b, o in zip(bits, ok) if not o]
    right = [b for b, o in zip(bits, ok) if o]
    if not wrong:
        return "agrees: " + ", ".join(bits) + f" ({against})"
    if not right:
        return "contradicts the paper: " + ", ".join(bits) + f" ({against})"
    return "contradicts the paper where " + ", ".join(wrong) + "; agrees where " + ", ".join(right) + f" ({against})"


# -- the claims table ---------------------------------------------------------------------------
def claims_rows(runs, study_rows, scen, paper_rows, param_rows, studies, cf_defs, distributions=None) -> list:
    """One row per claim of the paper: ``claim``, ``source``, ``paper``, ``ours``, ``ours_median``,
    ``ours_p05``, ``ours_p95``, ``reproduced`` (one of :data:`GRADES`), ``why``, ``evidence`` (the
    runs ``why`` rests on, all in ``runs``) and ``causal`` (whether ``why`` names a cause; then
    ``evidence`` holds a counterfactual run).

    ``runs``: name -> result of every single and counterfactual run; the others as for
    :func:`report_markdown`; ``cf_defs``: :func:`scenarios.paper.counterfactuals`.
    ``distributions``: quantity -> ensemble summary (:func:`scenarios.ensemble.summary` of each
    :data:`scenarios.ensemble.QUANTITIES`). With it, each Table 2 noise and vibration claim carries
    the ensemble's median and 5 % / 95 % percentiles (of the value without shaping; of ZV's change,
    in %, with shaping) and is graded on the whole interval: ``yes`` only if the grade holds at
    both percentiles and the median.
    """
    dist = distributions or {}
    from wiper_model import modal_analysis

    b, s = runs["baseline"], runs["shaped_zv"]
    ib, iz = runs["ideal_baseline"], runs["ideal_zv"]
    p = b.spec.wiper_parameters()
    cf = _cf_names(cf_defs)
    pw = {(r["quantity"], r["direction"]): (_num(r["without_shaping"]), _num(r["with_shaping"]), r["unit"])
          for r in paper_rows}
    f_sh = s.spec.shaper.f_hz
    rows = []
    # Table 2: noise and vibration, without and with shaping
    for kind, quantity, label in (("noise", "peak_acceleration", "Noise (peak acceleration)"),
                                  ("vibration", "spectral_peak_amplitude", "Vibration (spectral peak)")):
        get, unit, scale = _quantity(kind)
        for d in ("x", "y"):
            p0, p1, punit = pw[(quantity, d)]
            o0, o1 = get(b, d) * scale, get(s, d) * scale
            pc, oc = _pct(p1, p0), _pct(o1, o0)
            key = "peak" if kind == "noise" else "spectral"
            d0 = _scaled(dist.get(f"{key}_{d}"), scale)
            d1 = _scaled(dist.get(f"{key}_{d}_shaped"), scale)
            dc = dist.get(f"{key}_{d}_change_pct")
            if kind == "noise":
                why, ev, causal = _magnitude_why(runs, d, p0, cf, p.lip_model)
                grade = _worst(*(grade_value(v, p0) for v in (_interval(d0) or (o0,))))
                rows.append(_row(f"{label}, {d}, without shaping", "Table 2", f"{p0:g} {punit}",
                                 f"{o0:.3g} {unit}" + _interval_text(d0, unit=unit), grade,
                                 why + _spread_text(grade_value(o0, p0), grade), ev, causal, dist=d0))
            else:
                why = (f"not comparable: the paper's unit ({punit}) is neither an amplitude nor a density of "
                       "displacement; ours is the largest line of the single-sided amplitude spectrum (Hann window, "
                       f"from the first reversal to the end; {_spec_f(b, d):.4g} Hz). Only its change with shaping (next row) and the frequency compare.")
                rows.append(_row(f"{label}, {d}, without shaping", "Table 2", f"{p0:g} {punit}",
                                 f"{o0:.3g} {unit}" + _interval_text(d0, unit=unit), "no", why, dist=d0))
            why, ev, causal = _shaping_why(runs, get, d, oc, pc, cf, p.lip_model, f_sh, unit, scale,
                                           p0 if kind == "noise" else None)

            def graded(change, shaped):
                g = grade_change(change, pc)
                return g if kind == "vibration" else _worst(g, grade_value(shaped, p1))

            nominal = graded(oc, o1)
            grade = nominal
            if _interval(dc) is not None:
                grade = _worst(nominal, *(graded(c, None if kind == "vibration" else v)
                                          for c, v in zip(_interval(dc), _interval(d1) or (o1,) * 3)))
            rows.append(_row(f"{label}, {d}, with shaping (ZV)", "Table 2", f"{p1:g} {punit} ({_pf(pc)})",
                             f"{o1:.3g} {unit} ({_pf(oc)})" + _interval_text(dc, fmt="+.1f", unit="%"), grade,
                             why + _spread_text(nominal, grade), ev, causal, dist=dc))
    # Table 2: stick-slip and jump
    ss = b.metrics["stick_slip"]
    dur = s.spec.shaper.duration
    rows.append(_row("Stick-slip, x, without shaping: no time delay", "Table 2", "no time delay",
                     "no delay: the command is not shaped", "structural",
                     "the unshaped command reaches the drive at once, by construction"))
    rows.append(_row("Stick-slip, x, with shaping: time delay", "Table 2", "time delay",
                     f"the shaped command lags by the shaper's duration, {dur * 1e3:.3g} ms per reversal", "structural",
                     "a shaper delays its command by its duration, by construction"))
    for when in ("without", "with"):
        rows.append(_row(f"Stick-slip, y, {when} shaping: none", "Table 2", "none", "none", "structural",
                         "the model's tangential (friction) contact acts in x only"))
    for when in ("without", "with"):
        rows.append(_row(f"Jump, x, {when} shaping: none", "Table 2", "none", "none", "structural",
                         "the model lifts off in y only (contact normal to the glass)"))
    jt0, jt1, _ = pw[("jump_time", "y")]
    jb, js, jib, jiz = (r.metrics["jump"] for r in (b, s, ib, iz))

    def jtxt(j):
        return "none" if j["count"] == 0 else f"{j['count']} lift-offs, the first at {j['first_time_s']:.4g} s"

    t_end = b.spec.t_end
    causal = jb["count"] == 0 and jib["count"] > 0
    why = (f"the paper's jump time is after the end of its own ~20 s run, so it cannot be compared. Ours ({t_end:g} s): "
           f"{jtxt(jb)} with the default drive; {jtxt(jib)} with the ideal drive (`ideal_baseline`)"
           + (": the default drive's gradual reversal is why the blade stays on the glass." if causal else "."))
    rows.append(_row("Jump, y, without shaping", "Table 2", f"{jt0:g} s", jtxt(jb), "no", why,
                     ("baseline", "ideal_baseline"), causal))
    why = (f"ours: {jtxt(js)} shaped with the default drive; with the ideal drive ZV changes {jib['count']} lift-offs "
           f"to {jiz['count']} (`ideal_baseline` -> `ideal_zv`). The paper's shaped jump comes 0.1 s earlier, "
           "after the end of its run.")
    rows.append(_row("Jump, y, with shaping", "Table 2", f"{jt1:g} s", jtxt(js), "no", why, ("shaped_zv", "ideal_zv")))
    # section 3.1: frequencies, stick-slip, jump
    slip_modes = {sg: modal_analysis(p, "slip", s=float(sg)) for sg in (1, -1)}
    for d, idx in (("x", 0), ("y", 1)):
        pf = pw[("spectral_peak_frequency", d)][0]
        of = _spec_f(b, d)
        st = stroke_spectra(b, d)
        err = abs(of / pf - 1.0)
        grade = "yes" if err <= 0.01 else "partly" if err <= 0.1 else "no"
        parts = []
        for sg in (1, -1):
            if sg in st:
                e = st[sg]
                word = "forward" if sg > 0 else "backward"
                parts.append(f"{word} strokes (lip slipping s = {e['slip_sign']:+d}; linearised slip mode "
                             f"{slip_modes[sg].f_damped_hz[idx]:.4g} Hz) ring at {e['f_hz']:.4g} Hz with a line of "
                             f"{e['amp_m'] * 1e3:.2g} mm")
        win = max(st.items(), key=lambda kv: kv[1]["amp_m"]) if st else None
        why = (f"the stick modes are tuned to 92.72 / 128.2 Hz (structural). The lip slips "
               f"{100 * ss['slip_fraction']:.1f} % of the run, and in slip the modes move, differently for each slip "
               "direction. Each stroke direction on its own (Hann-windowed spectrum of each stroke, averaged): "
               + "; ".join(parts) + "."
               + (f" The whole-run peak ({of:.4g} Hz) is the {'forward' if win[0] > 0 else 'backward'} strokes' mode: "
                  "its line is the larger." if win and len(st) == 2 else ""))
        rows.append(_row(f"Spectral peak frequency, {d}", "section 3.1", f"{pf:g} Hz", f"{of:.4g} Hz", grade, why,
                         ("baseline",)))
    rows.append(_row("Stick-slip occurs, in x only", "section 3.1, Fig. 7", "x only",
                     f"x only; {ss['stick_to_slip']} stick-to-slip transitions, stuck {100 * ss['stick_fraction']:.1f} % "
                     "of the time", "structural",
                     "the friction contact is the model's only tangential law, and it acts in x: x only by construction; "
                     "that stick-slip occurs at all is measured."))
    rows.append(_row("The jump occurs, in y only", "section 3.1, Fig. 8", "y only",
                     f"y only; {jtxt(jb)} (default drive), {jtxt(jib)} (ideal drive)", "structural",
                     "lift-off is the loss of the normal (y) contact: y only by construction; whether it occurs depends "
                     "on the drive (row 'Jump, y, without shaping')."))
    rows.append(_row("Verification with finite elements (Figs 9-10)", "section 3.2", "agrees with Awang's FEM",
                     "not checked", "no", "Awang's finite-element results are not available to us"))
    # section 3.4: the parametric statements
    for prow in parametric_rows(study_rows, scen, param_rows, studies):
        if prow["paper_key"] == "contact_angle":
            continue
        claim_text, vib = PARAMETRIC_CLAIMS.get(prow["paper_key"], ("reduce unwanted noise", False))
        grade, ok = _parametric_grade(prow, vib)
        ours = (f"noise {_pf(prow['noise_x_pct'])} / {_pf(prow['noise_y_pct'])}, vibration "
                f"{_pf(prow['vibration_x_pct'])} / {_pf(prow['vibration_y_pct'])} (x / y)")
        rows.append(_row(f"{prow['parameter']} = {prow['value']:g}{_u(prow['unit'])}: {claim_text}", "section 3.4",
                         f"noise falls{', vibration rises' if vib else ''} (against {prow['nominal']:g})",
                         ours, grade, _parametric_text(prow, ok, vib)))
    ang = [r for r in parametric_rows(study_rows, scen, param_rows, studies) if r["paper_key"] == "contact_angle"]
    if ang:
        claim_text, _ = PARAMETRIC_CLAIMS["contact_angle"]
        res = [_parametric_grade(r, False) for r in ang]
        ends = " and ".join(f"{r['value']:g}" for r in ang)
        oks = [all(o) if o is not None else False for _, o in res]
        grade = "no" if any(o is None for _, o in res) else ("yes" if all(oks) else "partly" if any(oks) else "no")
        ours = "; ".join(f"{r['value']:g} {r['unit']}: noise {_pf(r['noise_x_pct'])} / {_pf(r['noise_y_pct'])}"
                         for r in ang)
        why = "; ".join(f"at {r['value']:g} {r['unit']}: " + _parametric_text(r, o, False) for r, (_, o) in zip(ang, res))
        more, evidence = _angle_why(runs, cf, p, ang[0]["nominal"])
        rows.append(_row(f"contact.angle {ends} deg: {claim_text}", "section 3.4",
                         f"noise falls at {ends} deg (against {ang[0]['nominal']:g})", ours, grade, why + more,
                         evidence, bool(evidence)))
    return rows


# -- report.md ----------------------------------------------------------------------------------
def _drive_text(p) -> str:
    if p.drive_model == "servo":
        return f"servo drive (f = {p.f_drive_hz:g} Hz, zeta = {p.zeta_drive:g})"
    if p.drive_model in ("ramp", "scurve"):
        return f"{p.drive_model} drive (t_rev = {p.t_rev_s:g} s)"
    if p.drive_model == "linkage":
        return f"linkage drive ({p.motor_rpm:g} rev/min)"
    return f"{p.drive_model} drive"


def _md_cell(text) -> str:
    return str(text).replace("|", "/").replace("\n", " ")


def is_calibrated_fit(p) -> bool:
    """True when the parameters ``p`` (``WiperParameters``) hold the calibration's fit."""
    from wiper_model.params import CALIBRATED_FIT

    names = p.to_names()
    return all(names[k] == v for k, v in CALIBRATED_FIT.items())


def _first_paragraph(runs, claims, cf) -> str:
    b, s = runs["baseline"], runs["shaped_zv"]
    p = b.spec.wiper_parameters()
    pk = {d: (_peak(b, d), _pct(_peak(s, d), _peak(b, d))) for d in ("x", "y")}
    sp = {d: _pct(_spec_amp(s, d), _spec_amp(b, d)) for d in ("x", "y")}
    by = {r["claim"]: r for r in claims}
    noise_rows = [by[f"Noise (peak acceleration), {d}, with shaping (ZV)"] for d in ("x", "y")]
    vib_rows = [by[f"Vibration (spectral peak), {d}, with shaping (ZV)"] for d in ("x", "y")]
    mag_rows = [by[f"Noise (peak acceleration), {d}, without shaping"] for d in ("x", "y")]
    counts = {g: sum(1 for r in claims if r["reproduced"] == g) for g in GRADES}
    para = [f"**What this study does not reproduce, with the current defaults** ({_drive_text(p)}, "
            f"blade.lip_model = {p.lip_model}, contact.stribeck_ratio = {p.stribeck_ratio:g}; {b.spec.t_end:g} s runs):"]

    def paper_pct(rows):
        return " / ".join(r["paper"].split("(")[-1].rstrip(")") for r in rows)

    peaks_ok = all(r["reproduced"] in ("yes", "partly") for r in noise_rows)
    spectra_ok = all(r["reproduced"] in ("yes", "partly") for r in vib_rows)
    def spread(rows):
        if any(r.get("ours_p05") is None for r in rows):
            return ""
        return ("; over the perturbed runs " + " / ".join(
            f"[{r['ours_p05']:+.1f}, {r['ours_p95']:+.1f}] %" for r in rows) + ", 5-95 %")

    peaks = (f"the peak acceleration by {_pf(pk['x'][1])} / {_pf(pk['y'][1])} (x / y; the paper: "
             f"{paper_pct(noise_rows)}{spread(noise_rows)})")
    spectra = (f"the spectral peak by {_pf(sp['x'])} / {_pf(sp['y'])} (the paper: {paper_pct(vib_rows)}"
               f"{spread(vib_rows)})")
    if not peaks_ok and not spectra_ok:
        para.append(f"**the shaping benefit.** ZV changes {peaks} and {spectra}.")
    elif not peaks_ok:
        para.append(f"**the shaping benefit on the peaks.** ZV changes {peaks}; its change of {spectra} is "
                    "reproduced.")
    elif not spectra_ok:
        para.append(f"**the shaping benefit on the spectral peak.** ZV changes {spectra}; its change of {peaks} "
                    "is reproduced.")
    if not all(r["reproduced"] == "yes" for r in mag_rows):
        para.append(
            f"**The magnitudes.** The baseline peaks at {pk['x'][0]:.3g} / {pk['y'][0]:.3g} m/s^2, "
            + " and ".join(f"{pk[d][0] / float(r['paper'].split()[0]):.2g}x" for d, r in zip("xy", mag_rows))
            + f" the paper's {mag_rows[0]['paper']} / {mag_rows[1]['paper']}.")
    if is_calibrated_fit(p):
        para.append(
            "**The defaults are the calibration's fit.** No setting we found gives both the paper's magnitudes and its "
            "shaping benefit: the defaults are the calibration's fit to Table 2 (ramp drive, lip fixed on "
            "its stop, fitted friction and damping; docs/model.md, \"Defaults from the calibration\"), a local "
            "minimum of a rough objective with lower points nearby that lead to the same conclusions, so the "
            "numbers above are close to the best agreement this model reaches. The paper's numbers fit this regime, a fixed "
            "lip driven with acceleration steps: calibrated under an S-curve reversal the model matches the peaks "
            "but ZV cuts no spectral peak, under the paper's 30 cycles/min linkage not even the peaks come near, and "
            "with the compliant flip its peaks stay above the paper's (docs/model.md, \"Which regime the "
            "paper's numbers fit\"; `python -m benchmarks regimes`).")
    par = [r for r in claims if r["source"] == "section 3.4"]
    noise_up = [r["claim"].split(":")[0] for r in par if "noise x rises" in r["why"] or "noise y rises" in r["why"]]
    vib_down = [r["claim"].split(":")[0] for r in par if "vibration x falls" in r["why"] or "vibration y falls" in r["why"]]
    if noise_up or vib_down:
        txt = ("**The parametric statements.** The paper names values that reduce noise while vibration rises "
               f"(section 3.4); {sum(1 for r in par if r['reproduced'] == 'yes')} of its {len(par)} statements "
               "hold here. We contradict it")
        bits = []
        if noise_up:
            bits.append("where noise rises (in x or y): " + ", ".join(noise_up))
        if vib_down:
            bits.append("where vibration falls (in x or y): " + ", ".join(vib_down))
        para.append(txt + " " + "; and ".join(bits) + ".")
    para.append(
        f"Of the {len(claims)} claims in the table below, {counts['yes']} are reproduced, {counts['partly']} partly, "
        f"{counts['no']} not, and {counts['structural']} agree only because of the model's structure (not counted as "
        "reproduced). Where a \"why\" names a cause, the runs that show it are named beside it and listed under "
        "*Counterfactual runs*.")
    return " ".join(para[:1]) + " " + " ".join(para[1:]) + "\n"


#: distributions.csv quantities -> (label, unit, scale, format) in the report.
_DIST_LABELS = {
    "peak_x": ("peak |a_x|, unshaped", "m/s^2", 1.0, ".3g"), "peak_y": ("peak |a_y|, unshaped", "m/s^2", 1.0, ".3g"),
    "peak_x_shaped": ("peak |a_x|, ZV", "m/s^2", 1.0, ".3g"), "peak_y_shaped": ("peak |a_y|, ZV", "m/s^2", 1.0, ".3g"),
    "peak_x_change_pct": ("ZV's change of peak |a_x|", "%", 1.0, "+.1f"),
    "peak_y_change_pct": ("ZV's change of peak |a_y|", "%", 1.0, "+.1f"),
    "spectral_x": ("spectral peak x, unshaped", "mm", 1e3, ".3g"),
    "spectral_y": ("spectral peak y, unshaped", "mm", 1e3, ".3g"),
    "spectral_x_shaped": ("spectral peak x, ZV", "mm", 1e3, ".3g"),
    "spectral_y_shaped": ("spectral peak y, ZV", "mm", 1e3, ".3g"),
    "spectral_x_change_pct": ("ZV's change of the spectral peak x", "%", 1.0, "+.1f"),
    "spectral_y_change_pct": ("ZV's change of the spectral peak y", "%", 1.0, "+.1f"),
    "peak_x_per_stroke": ("peak |a_x| of each stroke, unshaped", "m/s^2", 1.0, ".3g"),
    "peak_y_per_stroke": ("peak |a_y| of each stroke, unshaped", "m/s^2", 1.0, ".3g"),
}


def _distribution_section(rows) -> list:
    L = ["## Headline numbers as distributions\n",
         "A number that moves by more than its own claimed effect under a 2 % change of an uncertain parameter is "
         "not one number. Each Table 2 quantity below is also given over an ensemble: the baseline and ZV runs "
         "repeated with the drive's reversal time, the static friction and the three damping ratios each drawn "
         "within 2 % of the defaults (seeded; the shaper is the nominal design), on the in-process core; and the "
         "baseline's peaks over its strokes. The claims above are graded on the whole 5-95 % interval. All "
         "numbers: `distributions.csv`.\n",
         "| quantity | nominal | median | 5 % | 95 % | over |", "|---|---|---|---|---|---|"]
    for r in rows:
        label, unit, scale, fmt = _DIST_LABELS.get(r["quantity"], (r["quantity"], "", 1.0, ".4g"))

        def f(v):
            return "-" if v is None else f"{v * scale:{fmt}}"

        L.append(f"| {label} ({unit}) | {f(r['nominal'])} | {f(r['median'])} | {f(r['p05'])} | {f(r['p95'])} | "
                 f"{r['over']} |")
    L.append("")
    return L


def _convergence_section(rows) -> list:
    runs = list(dict.fromkeys(r["run"] for r in rows))
    bad = {r["run"] for r in rows if not r["within"]}
    L = ["## Substep convergence of the headline runs\n",
         "Each headline run again at half the wiper's substep (`wiper-cosim run NAME --convergence` does the same "
         "for any run): converged when the event counts move by at most 5 % and the peaks and spectral peaks by at "
         "most 2 %. " + (f"**Not converged: {', '.join(f'`{n}`' for n in runs if n in bad)}**; read their numbers as "
                         "uncertain by the changes below." if bad else "All are converged.")
         + " All numbers: `convergence.csv`.\n",
         "| run | quantity | at h | at h/2 | change | allowed |", "|---|---|---|---|---|---|"]
    for r in rows:
        if r["change"] is None:
            L.append(f"| {r['run']} | {r['quantity']} | - | - | - | - |")
            continue
        mark = "" if r["within"] else " **(over)**"
        L.append(f"| {r['run']} | {r['quantity']} | {r['at_h']:.5g} | {r['at_h2']:.5g} | {100 * r['change']:.2f} %{mark} | "
                 f"{100 * r['tolerance']:.0f} % |")
    L.append("")
    return L


def _claims_table(claims) -> list:
    L = ["| claim | source | paper | ours | reproduced | why |", "|---|---|---|---|---|---|"]
    for r in claims:
        L.append(f"| {_md_cell(r['claim'])} | {r['source']} | {_md_cell(r['paper'])} | {_md_cell(r['ours'])} | "
                 f"**{r['reproduced']}** | {_md_cell(r['why'])} |")
    return L


def _cf_table(runs, cf_defs) -> list:
    L = ["| run | changed against | change | shaper | peak a_x | peak a_y | spectral peak x (mm @ Hz) | "
         "spectral peak y (mm @ Hz) | residual x (mm) | jumps |", "|---|---|---|---|---|---|---|---|---|---|"]
    pairs = [("baseline", "baseline", "-")] + [(n, b, w) for n, b, _, w in cf_defs]
    pairs.insert(1, ("shaped_zv", "baseline", "ZV shaper"))
    pairs.insert(2, ("ideal_baseline", "baseline", "ideal drive"))
    pairs.insert(3, ("ideal_zv", "ideal_baseline", "ZV shaper"))
    for name, base, what in pairs:
        r = runs[name]
        L.append(f"| `{name}` | `{base}` | {what} | {r.spec.shaper.method} | {_peak(r, 'x'):.4g} | {_peak(r, 'y'):.4g} | "
                 f"{_spec_amp(r, 'x') * 1e3:.3g} @ {_spec_f(r, 'x'):.4g} | {_spec_amp(r, 'y') * 1e3:.3g} @ {_spec_f(r, 'y'):.4g} | "
                 f"{(_resid(r, 'x') or 0) * 1e3:.3g} | {r.metrics['jump']['count']} |")
    return L


def _cf_effects(runs, cf_defs) -> list:
    cf = _cf_names(cf_defs)
    lip_default = runs["baseline"].spec.wiper_parameters().lip_model
    L = ["| ZV against unshaped, with | peak a_x | peak a_y | spectral peak x | spectral peak y | residual x |",
         "|---|---|---|---|---|---|"]
    for label, _, a, b in [("the defaults", "", "baseline", "shaped_zv")] + _shaping_candidates(cf, lip_default):
        ra, rb = runs[a], runs[b]
        L.append(f"| {label} (`{a}` -> `{b}`) | {_pf(_pct(_peak(rb, 'x'), _peak(ra, 'x')))} | "
                 f"{_pf(_pct(_peak(rb, 'y'), _peak(ra, 'y')))} | {_pf(_pct(_spec_amp(rb, 'x'), _spec_amp(ra, 'x')))} | "
                 f"{_pf(_pct(_spec_amp(rb, 'y'), _spec_amp(ra, 'y')))} | {_pf(_pct(_resid(rb, 'x'), _resid(ra, 'x')))} |")
    return L


def _parametric_table(study_rows, scen, param_rows, studies) -> list:
    L = ["| parameter = value (nominal) | the paper says | noise x | noise y | vibration x | vibration y | "
         "ZV's effect on noise x / y there | verdict |", "|---|---|---|---|---|---|---|---|"]
    for r in parametric_rows(study_rows, scen, param_rows, studies):
        claim, vib = PARAMETRIC_CLAIMS.get(r["paper_key"], ("", False))
        grade, ok = _parametric_grade(r, vib)
        L.append(f"| {r['parameter']} = {r['value']:g}{_u(r['unit'])} ({r['nominal']:g}) | {claim} | {_pf(r['noise_x_pct'])} | "
                 f"{_pf(r['noise_y_pct'])} | {_pf(r['vibration_x_pct'])} | {_pf(r['vibration_y_pct'])} | "
                 f"{_pf(r['noise_x_zv_pct'])} / {_pf(r['noise_y_zv_pct'])} | {grade}: {_parametric_text(r, ok, vib)} |")
    return L


def _shaping_range(study_rows, scen) -> str:
    """ZV's effect over each whole study: the range of shaped-against-unshaped changes."""
    parts = []
    for name, rows in study_rows.items():
        param = scen[name].sweep["parameter"]
        ch = {"peak_accel_x": [], "peak_accel_y": [], "spectral_peak_x_m": []}
        for r in rows:
            if r["method"] == "none":
                z = next((q for q in rows if q["method"] != "none" and q[param] == r[param]), None)
                for k in ch:
                    if z and r.get(k) is not None and z.get(k) is not None:
                        ch[k].append(_pct(z[k], r[k]))
        if ch["peak_accel_x"]:
            parts.append(f"{name}: peak a_x {min(ch['peak_accel_x']):+.1f} to {max(ch['peak_accel_x']):+.1f} %, "
                         f"peak a_y {min(ch['peak_accel_y']):+.1f} to {max(ch['peak_accel_y']):+.1f} %, "
                         f"spectral peak x {min(ch['spectral_peak_x_m']):+.1f} to {max(ch['spectral_peak_x_m']):+.1f} %")
    return "; ".join(parts)


def _command_section(command_facts, realisation_runs, spec) -> list:
    L = []
    sh = spec.shaper
    L.append(
        f"The ZV shaper's impulses ({', '.join(f'{a:.4f}' for a in sh.amplitudes)} at "
        f"{', '.join(f'{t * 1e3:.4g}' for t in sh.times)} ms) fall between the samples of the {spec.dt * 1e3:g} ms "
        "communication step, so the filter spreads them over neighbouring samples. How it does that decides whether "
        "the shaped command stays a command the drive can follow. Measured on the study's square command "
        f"(+-{spec.v0:g} m/s):\n")
    L.append("| realisation | taps | smallest tap | command min / max (m/s) | monotone through every reversal | "
             "residual vibration at the design mode | worst over 0.9-1.1 x f | measured residual x (mm) | peak a_x / a_y |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for m, f in command_facts.items():
        r = realisation_runs.get(m)
        meas = (f"{(_resid(r, 'x') or 0) * 1e3:.4g}", f"{_peak(r, 'x'):.4g} / {_peak(r, 'y'):.4g}") if r else ("-", "-")
        L.append(f"| `{m}`{' (default)' if m == 'positive' else ''} | {f['taps']} | {f['min_tap']:.3g} | "
                 f"{f['y_min']:.4g} / {f['y_max']:.4g} | {'yes' if f['monotone'] else 'no'} | {f['V_design']:.2g} | "
                 f"{f['V_band_max']:.3g} | {meas[0]} | {meas[1]} |")
    L.append("")
    any_run = next(iter(realisation_runs.values()), None)
    if any_run is not None:
        p = any_run.spec.wiper_parameters()
        L.append(
            f"Residual vibration at the design mode: Singer-Seering's, of the realised impulse train (1 = unshaped). "
            f"The measured residual is the run `{any_run.spec.name}` ({_drive_text(p)}, blade.lip_model = {p.lip_model}, "
            "where the command reaches the blade and ZV acts): the study's own run for the default realisation "
            "(`shaper.realisation = positive`, the InputShaper FMU's default), repeated on the cores in process for "
            "the other (`--set shaper.realisation=matched` runs it through the FMUs). `matched` keeps each "
            "impulse's mean delay with negative taps, so a shaped reversal overshoots the command's range and turns "
            "back; `positive` (the default) keeps every tap >= 0 and is as exact at the design mode.\n")
    return L


def report_markdown(single, study_rows, scen, t2, figs, backend, spec0, ref_dir, studies, *, counterfactual=None,
                    cf_defs=(), claims=None, param_rows=None, command_facts=None, realisation_runs=None,
                    distributions=None, convergence=None) -> str:
    """``report.md`` of the paper study.

    ``single``: scenario name -> result of every single run; ``study_rows``: study name -> its
    rows (:func:`scenarios.results.sweep_rows`); ``scen``: name -> scenario; ``t2``:
    :func:`table2_rows`; ``figs``: ``[(file name, caption), ...]``; ``backend``: the
    ``BackendSpec`` the runs went through; ``spec0``: a run spec (step, duration);
    ``ref_dir``: the folder the paper's numbers came from (only its name is printed);
    ``studies``: ``[(name, paper parameter key, ...), ...]`` in report order;
    ``counterfactual``: name -> result of each counterfactual run (``cf_defs``:
    :func:`scenarios.paper.counterfactuals`); ``claims``: :func:`claims_rows`; ``param_rows``:
    the paper's ``paper_parametric.csv`` rows by parameter key; ``command_facts`` /
    ``realisation_runs``: the shaped command with each realisation (:mod:`scenarios.paper`).
    """
    from wiper_model import modal_analysis

    runs = {**single, **(counterfactual or {})}
    b, s = single["baseline"], single["shaped_zv"]
    p = b.spec.wiper_parameters()
    stick = modal_analysis(p, "stick")
    mb, ms = b.metrics, s.metrics
    sh = s.spec.shaper
    L = ["# The paper's study, reproduced by co-simulation\n"]
    if claims:
        L.append(_first_paragraph(runs, claims, _cf_names(cf_defs)))
    L.append(
        "Generated by `wiper-cosim paper`; every number below comes from the runs written beside this file "
        "(`runs/*/metrics.json`, `table2.csv`, `claims.csv`, `counterfactuals.csv`, the study CSVs). Backend: "
        f"**{backend.kind}**"
        + (f" (`{Path(backend.wiper_fmu).name}` + `{Path(backend.shaper_fmu).name}` through fmpy)" if backend.kind == "fmu" else "")
        + f"; {spec0.t_end:g} s per run at a communication step of {spec0.dt:g} s, "
        f"wiper substep {p.max_substep_s:g} s; drive: {_drive_text(p)}; Python {platform.python_version()}. "
        f"The paper's numbers: `{Path(ref_dir).name}/paper_reported.csv` and `paper_parametric.csv`. The model: "
        "`docs/model.md`.\n"
    )
    if claims:
        L.append("## The paper's claims against ours\n")
        L.append(
            "Graded `yes` (within 25 % of the paper's value; for a change with shaping, the same sign and between half "
            "and twice its size), `partly` (within a factor 2; the same sign and at least "
            f"{NO_EFFECT_PCT:g} %), `no`, or `structural` (agrees because of how the model is built: not a "
            "reproduction).\n")
        L.extend(_claims_table(claims))
        L.append("")
    if distributions:
        L.extend(_distribution_section(distributions))
    if convergence:
        L.extend(_convergence_section(convergence))
    if counterfactual:
        L.append("## Counterfactual runs\n")
        L.append("Each is a single run of the study with one candidate cause changed; the claims above cite them "
                 "by name. Their metrics are also in `counterfactuals.csv`.\n")
        L.extend(_cf_table(runs, cf_defs))
        L.append("")
        L.append("What ZV shaping does in each pair (a counterfactual \"shows the benefit\" when ZV cuts a quantity by "
                 f"at least {BENEFIT_PCT:g} %):\n")
        L.extend(_cf_effects(runs, cf_defs))
        L.append("")
    if param_rows is not None:
        L.append("## The paper's parametric statements against ours\n")
        L.append(
            "The paper (section 3.4) names values that \"reduce unwanted noise\" while \"unwanted vibration is "
            "increased\", without curves we can read numbers from. Each value against the study's nominal one "
            "(unshaped; noise: peak |a|; vibration: the spectral peak of the displacement):\n")
        L.extend(_parametric_table(study_rows, scen, param_rows, studies))
        L.append("")
        rng = _shaping_range(study_rows, scen)
        if rng:
            L.append(f"ZV shaping across each whole study (shaped against unshaped at each value): {rng}.\n")
    if command_facts:
        L.append("## The shaped command\n")
        L.extend(_command_section(command_facts, realisation_runs or {}, s.spec))
    # Table 2
    L.append("## Table 2: without and with input shaping (ZV, the paper's two-impulse shaper)\n")
    L.append(
        f"Shaper: {sh.method}, tuned by **{sh.tuning}** to f = {sh.f_hz:.5g} Hz, zeta = {sh.zeta:.4g} "
        f"(duration {sh.duration * 1e3:.4g} ms; impulses {', '.join(f'{a:.4f}' for a in sh.amplitudes)} at "
        f"{', '.join(f'{t * 1e3:.4g}' for t in sh.times)} ms).\n"
    )
    L.append("| quantity | dir | paper without | paper with | paper change | ours without | ours with | ours change | unit (paper / ours) |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for r in t2:
        L.append(
            f"| {r['quantity']} | {r['direction']} | {_fmt(r['paper_without_shaping'])} | {_fmt(r['paper_with_shaping'])} | "
            f"{_pf(r['paper_change_pct'])} | {_fmt(r['ours_without_shaping'])} | {_fmt(r['ours_with_shaping'])} | "
            f"{_pf(r['ours_change_pct'])} | {r['paper_unit'] or '-'} / {r['ours_unit']} |"
        )
    L.append("")
    # the rest of the differences: definitions the claims rest on
    L.append("## Differences from the paper, and why\n")
    ax_b, ay_b = _peak(b, "x"), _peak(b, "y")
    L.append(
        f"**Peaks.** The peaks are running maxima over every internal substep of the wiper FMU (sampled at the "
        f"communication points: {mb['noise']['x'].get('peak_abs_accel_sampled', ax_b):.4g} / "
        f"{mb['noise']['y'].get('peak_abs_accel_sampled', ay_b):.4g} m/s^2). The paper does not state how its drive "
        f"reverses; the default is the {_drive_text(p)} (docs/model.md).\n")
    vx, vy = mb["vibration"]["x"], mb["vibration"]["y"]
    L.append(
        f"**Spectra.** Ours: {vx['spectral_peak_amplitude_m'] * 1e3:.3g} mm at {vx['spectral_peak_frequency_hz']:.4g} Hz (x) and "
        f"{vy['spectral_peak_amplitude_m'] * 1e3:.3g} mm at {vy['spectral_peak_frequency_hz']:.4g} Hz (y): the single-sided "
        "amplitude spectrum of the displacement relative to the drive over the whole run (rectangular window, "
        f"{1 / spec0.t_end:.3g} Hz resolution), searched in {mb['definitions']['spectral_band_hz'][0]:g}-"
        f"{mb['definitions']['spectral_band_hz'][1]:g} Hz. The stick-mode analysis gives {stick.f_undamped_hz[0]:.5g} and "
        f"{stick.f_undamped_hz[1]:.5g} Hz (undamped; tuned to the paper's 92.72 / 128.2). "
        + _identified_text(single)
        + "The figures draw the envelope of this spectrum (its largest line in each 1 Hz bin), the metric's peak on it.\n"
    )
    ss = mb["stick_slip"]
    n_rev = len(b.spec.reversal_times())
    L.append(
        f"**Stick-slip and jump.** {ss['stick_to_slip']} stick-to-slip transitions over the {n_rev} reversals of the "
        f"baseline, the lip stuck {100 * ss['stick_fraction']:.2f} % of the time (shaped: "
        f"{ms['stick_slip']['stick_to_slip']}, {100 * ms['stick_slip']['stick_fraction']:.2f} %). "
        + _jump_study_text(study_rows, scen) + "\n"
    )
    L.append("**Parametric trends** (unshaped / ZV-shaped, lowest to highest value):\n")
    for name, pkey, *_ in studies:
        rows = study_rows[name]
        param = scen[name].sweep["parameter"]
        for key, what in (("peak_accel_x", "peak |a_x|"), ("peak_accel_y", "peak |a_y|"),
                          ("spectral_peak_x_m", "x spectral peak"), ("jumps", "jumps")):
            parts = []
            for mth in scen[name].sweep["methods"]:
                word, lo, hi = _trend(rows, param, key, mth)
                scale = 1e3 if key.endswith("_m") else 1.0
                unit_s = " mm" if key.endswith("_m") else (" m/s^2" if key.startswith("peak") else "")
                parts.append(f"{'unshaped' if mth == 'none' else mth}: {word} ({_fmt(lo * scale if lo is not None else None)} to "
                             f"{_fmt(hi * scale if hi is not None else None)}{unit_s})")
            L.append(f"- {param} ({pkey}), {what}: " + "; ".join(parts))
    L.append("")
    L.append("**Shaper families.** Every single run of the study (residual vibration: mean over the reversals, from the end "
             "of the shaper's impulses to the next reversal):\n")
    L.extend(_family_table(single))
    L.append("")
    L.append("The paper's equations (30)-(32) are printed with typos; docs/model.md gives the model we implement.\n")
    L.append("## Figures\n")
    for fname, caption in figs:
        L.append(f"![{caption}]({fname})\n")
        L.append(f"*{caption}*\n")
    L.append("## Metric definitions\n")
    L.append(
        "- Noise: peak |acceleration| `blade.ax` / `blade.ay` (running maximum over every internal substep), and the RMS "
        "acceleration in the paper's bands (chatter < 100 Hz, reversal 100-500 Hz, squeal 500-1000 Hz; a band above the "
        "Nyquist frequency of the communication step is flagged incomplete), from the single-sided spectrum by Parseval.\n"
        "- Vibration: the largest line of the single-sided amplitude spectrum of the displacement (x: `blade.x - drive.x`, "
        "y: `blade.y`), mean removed, in the search band; residual vibration: the peak of the 20 Hz high-passed "
        "displacement after each reversal, from the end of the shaper's impulse train to the next reversal.\n"
        "- Stick-slip: stick time fraction at the communication points, stick-to-slip transitions (the FMU's exact "
        "counter `contact.n_slip`); jump: lift-offs (`contact.n_jump`), first lift-off time and total lifted time.\n"
        "- Grades of the claims table: see its heading; the functions are `grade_value` and `grade_change` in "
        "`scenarios/paper_report.py`.\n"
        "See `scenarios/metrics.py` for the exact formulas.\n"
    )
    return "\n".join(L)
