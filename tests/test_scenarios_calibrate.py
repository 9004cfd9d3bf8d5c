"""Calibration (scenarios/calibrate.py, `wiper-cosim calibrate`): the paper's targets, every bad
input with its exact message and exit code 2, the bounded coordinates, the Jacobian uncertainty
against closed forms, seeded starts, and short seeded fits that recover a known parameter from
synthetic targets (quantities and a trace)."""
import csv
import json
import math

import numpy as np
import pytest

from scenarios import calibrate as C
from scenarios import cli
from scenarios import shaping_map as SM

#: The fits below start from a fixed base, not from the defaults (which are themselves the paper fit):
#: the ramp drive and the fixed lip with the uncalibrated v2 friction and damping.
RAMP_FIXED = {"drive.model": "ramp", "blade.lip_model": "fixed", "drive.t_rev": 0.1, "contact.mu_s": 0.36,
              "contact.stribeck_ratio": 1.2, "contact.v_s": 0.02, "arm.zeta_x": 0.03, "contact.zeta_n": 0.03,
              "blade.zeta_lip": 0.2}


def base_names(**kw):
    return SM.map_base_parameters({**RAMP_FIXED, **kw}).to_names()


def write(path, text):
    path.write_text(text)
    return path


# -- targets -----------------------------------------------------------------------------------------
def test_paper_target_is_table_2():
    t = {(x.quantity, x.direction): x for x in C.paper_targets()}
    assert len(t) == 6
    assert t[("peak_acceleration", "x")].value == 4.3 and t[("peak_acceleration_shaped", "x")].value == 3.7
    assert t[("peak_acceleration", "y")].value == 1.5 and t[("peak_acceleration_shaped", "y")].value == 1.3
    assert t[("spectral_peak_change", "x")].value == pytest.approx(-0.25)
    assert t[("spectral_peak_change", "y")].value == pytest.approx(0.0027 / 0.0042 - 1)
    assert t[("peak_acceleration", "x")].weight == 10.0 and t[("spectral_peak_change", "y")].weight == 20.0


def test_target_file_is_read_with_sources(tmp_path):
    f = write(tmp_path / "t.csv", "quantity,direction,value,weight,note\npeak_acceleration,x,4.3,10,a\n\n"
                                  "spectral_peak_change,y,-0.36,20,b\n")
    got = C.read_targets(f)
    assert [(t.quantity, t.direction, t.value, t.weight, t.source) for t in got] == [
        ("peak_acceleration", "x", 4.3, 10.0, f"{f}, row 2"), ("spectral_peak_change", "y", -0.36, 20.0, f"{f}, row 4")]


@pytest.mark.parametrize("text, message", [
    ("quantity,direction,value\npeak_acceleration,x,4.3\n",
     "{f}, row 1: missing column(s) weight: a target file needs the columns quantity, direction, value, weight"),
    ("quantity,direction,value,weight\npeak_acceleration,x,4.3,1\npeak_accel,y,1.5,1\n",
     "{f}, row 3, column quantity: 'peak_accel' is not a target quantity: must be one of peak_acceleration, "
     "peak_acceleration_shaped, spectral_peak_frequency, peak_acceleration_change, spectral_peak_change, "
     "residual_change, trace_time, trace_spectrum"),
    ("quantity,direction,value,weight\npeak_acceleration,z,4.3,1\n",
     "{f}, row 2, column direction: 'z' is not allowed: must be x or y"),
    ("quantity,direction,value,weight\npeak_acceleration,x,four,1\n",
     "{f}, row 2, column value: 'four' is not allowed: must be a finite number"),
    ("quantity,direction,value,weight\npeak_acceleration,x,4.3,\n",
     "{f}, row 2, column weight: '' is not allowed: must be a finite number > 0"),
    ("quantity,direction,value,weight\npeak_acceleration,x,4.3,-1\n",
     "{f}, row 2, column weight: '-1' is not allowed: must be a finite number > 0"),
    ("quantity,direction,value,weight\npeak_acceleration,x,-4.3,1\n",
     "{f}, row 2, column value: '-4.3' is not allowed: a peak_acceleration must be > 0"),
    ("quantity,direction,value,weight\nspectral_peak_change,x,-25,1\n",
     "{f}, row 2, column value: '-25' is not allowed: a change must be > -1 (a fraction: -0.25 is a 25 % cut)"),
    ("quantity,direction,value,weight\n", "{f}: no target rows below the header"),
    ("", "{f}, row 1: empty file: a target file needs the columns quantity, direction, value, weight"),
])
def test_bad_target_file_names_file_row_and_column(tmp_path, text, message):
    f = write(tmp_path / "targets.csv", text)
    with pytest.raises(C.CalibrationError) as info:
        C.read_targets(f)
    assert str(info.value) == message.format(f=f)


def _trace_file(path, t, a, column="blade.ax"):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", column])
        w.writerows(zip(t, a))
    return path


def test_bad_trace_names_file_row_and_column(tmp_path):
    t = np.arange(100) * 1e-3
    t_bad = t.copy()
    t_bad[40:] += 5e-4                 # the step from row 41 to row 42 is 1.5 ms
    _trace_file(tmp_path / "tr.csv", t_bad, np.sin(t))
    targets = write(tmp_path / "t.csv", "quantity,direction,value,weight\ntrace_time,x,tr.csv,1\n")
    with pytest.raises(C.CalibrationError) as info:
        C.read_targets(targets)
    assert str(info.value) == (f"{tmp_path / 'tr.csv'}, row 42, column time: the time base is not uniform: step 0.0015 s "
                               f"where the first step is 0.001 s (named in {targets}, row 2, column value) "
                               "(resample the trace to a fixed step)")
    _trace_file(tmp_path / "tr.csv", t, np.sin(t), column="accel")
    with pytest.raises(C.CalibrationError, match=r"tr.csv, row 1: missing column\(s\) blade.ax .*: a trace needs the "
                                                 r"columns time and blade.ax \(or acceleration\)"):
        C.read_targets(targets)
    _trace_file(tmp_path / "tr.csv", t[:10], np.sin(t[:10]))
    with pytest.raises(C.CalibrationError, match=r"tr.csv: 10 samples: a trace needs at least 64"):
        C.read_targets(targets)
    write(tmp_path / "t.csv", "quantity,direction,value,weight\ntrace_time,x,missing.csv,1\n")
    with pytest.raises(C.CalibrationError, match=r"missing.csv: cannot read the trace \(named in .*row 2, column value\)"):
        C.read_targets(targets)


# -- free parameters -----------------------------------------------------------------------------------
def test_free_parameters_default_bounds_scale_and_refusals():
    got = C.parse_free("drive.t_rev, contact.mu_s=0.4:0.9,arm.zeta_x", "ramp")
    assert [(p.name, p.lo, p.hi, p.log) for p in got] == [
        ("drive.t_rev", 0.02, 0.5, True), ("contact.mu_s", 0.4, 0.9, False), ("arm.zeta_x", 0.01, 0.2, True)]
    cases = [
        ("contact.muu", "ramp", "--free 'contact.muu': 'contact.muu' is not a model parameter: must be one of "),
        ("contact.mu_s=0.001:3", "ramp", "--free 'contact.mu_s=0.001:3': bounds [0.001, 3] are outside the range of "
                                         "contact.mu_s: must be within [0.01, 2] 1"),
        ("contact.mu_s=0.9:0.4", "ramp", "--free 'contact.mu_s=0.9:0.4': bounds [0.9, 0.4] are not allowed: must be LO < HI"),
        ("contact.mu_s=0.4", "ramp", "--free 'contact.mu_s=0.4': bounds must be LO:HI"),
        ("contact.mu_s=a:1", "ramp", "--free 'contact.mu_s=a:1': LO: 'a' is not allowed: must be a finite number"),
        ("drive.t_rev", "servo", "--free 'drive.t_rev': drive.t_rev has no effect with drive.model = 'servo': it acts "
                                 "with drive.model = 'ramp' or 'scurve'"),
        ("arm.zeta_x,arm.zeta_x", "ramp", "--free 'arm.zeta_x': arm.zeta_x is given twice"),
        ("", "ramp", "--free: no parameter given: name at least one (NAME or NAME=LO:HI)"),
    ]
    for text, drive, message in cases:
        with pytest.raises(C.CalibrationError) as info:
            C.parse_free(text, drive)
        assert str(info.value).startswith(message), str(info.value)
    assert C.default_free("servo") == "drive.f_hz,contact.mu_s,contact.stribeck_ratio,arm.zeta_x"
    assert C.default_free("ideal") == "contact.mu_s,contact.stribeck_ratio,arm.zeta_x"


@pytest.mark.parametrize("p", [C.FreeParameter("a", 0.02, 0.5, True, "s"), C.FreeParameter("b", 0.3, 1.2, False, "1")])
def test_bounded_coordinate_round_trips_and_its_derivative(p):
    for v in (p.lo, 0.5 * (p.lo + p.hi), p.hi):
        assert p.value(p.u(v)) == pytest.approx(v, rel=1e-12)
    assert p.value(-0.5) == p.lo and p.value(1.5) == p.hi
    h = 1e-6
    assert p.dvalue_du(0.4) == pytest.approx((p.value(0.4 + h) - p.value(0.4 - h)) / (2 * h), rel=1e-6)


# -- minima and profile-likelihood intervals ----------------------------------------------------------
class _Linear:
    """A problem with residuals ``A u - b``: its profile likelihood is known in closed form."""

    def __init__(self, A, b):
        self.A, self.b = np.asarray(A, float), np.asarray(b, float)
        self.free = [C.FreeParameter(n, 0.0, 1.0, False, "1") for n in "ab"[: self.A.shape[1]]]

    def residuals_many(self, points):
        return [self.A @ np.asarray(u) - self.b for u in points]


def test_profile_intervals_are_the_closed_form_ones_of_a_linear_problem():
    # correlated parameters: the profile (others re-fitted) is wider than the cut (others fixed)
    pr = _Linear([[20.0, 10.0], [0.0, 10.0], [5.0, 5.0]], [10.0, 4.0, 3.5])
    u_best = np.linalg.lstsq(pr.A, pr.b, rcond=None)[0]
    f = pr.residuals_many([u_best])[0]
    sigma = np.sqrt(np.diag(np.linalg.inv(pr.A.T @ pr.A)))
    got = C.profile_intervals(pr, u_best, 0.5 * float(f @ f), [4 * s for s in sigma], 1e-3)
    for j, name in enumerate("ab"):
        iv = got[name]
        assert not iv["lo_open"] and not iv["hi_open"]
        assert iv["lo"] == pytest.approx(u_best[j] - sigma[j], abs=0.03 * sigma[j])
        assert iv["hi"] == pytest.approx(u_best[j] + sigma[j], abs=0.03 * sigma[j])
        cut = 1.0 / np.sqrt(pr.A[:, j] @ pr.A[:, j])
        assert iv["hi"] - iv["lo"] > 2 * cut * 1.05
    # an interval that reaches the end of its grid says so
    wide = C.profile_intervals(pr, u_best, 0.5 * float(f @ f), [0.3 * s for s in sigma], 1e-3)
    assert wide["a"]["lo_open"] and wide["a"]["hi_open"]


def test_a_profile_that_passes_below_the_best_names_the_lower_point():
    """A best point that is not the lowest of its neighbourhood (the rough objectives of stick-slip
    have many): the profile finds the lower cost and says where; at the true optimum it does not."""
    pr = _Linear([[20.0, 10.0], [0.0, 10.0], [5.0, 5.0]], [10.0, 4.0, 3.5])
    u_opt = np.linalg.lstsq(pr.A, pr.b, rcond=None)[0]
    f = pr.residuals_many([u_opt])[0]
    at_opt = C.profile_intervals(pr, u_opt, 0.5 * float(f @ f), [0.1, 0.1], 1e-3)
    assert all(iv["below_best"] is None for iv in at_opt.values())
    off = u_opt + np.array([0.05, 0.0])  # "the best" of a fit that stopped short
    g = pr.residuals_many([off])[0]
    got = C.profile_intervals(pr, off, 0.5 * float(g @ g), [0.1, 0.1], 1e-3)
    value, cost = got["a"]["below_best"]
    assert cost < 0.5 * float(g @ g) and abs(value - u_opt[0]) < abs(off[0] - u_opt[0])
    assert got["b"]["below_best"] is not None  # re-fitting a moves b's profile below too


class _Fit:
    def __init__(self, x, cost):
        self.x, self.cost = np.array(x), cost


def test_minima_merge_starts_that_end_together_and_list_the_others_by_cost():
    pr = _Linear([[1.0, 0.0], [0.0, 1.0]], [0.0, 0.0])
    runs = [{"stage": "start", "fit": _Fit([0.50, 0.50], 3.0)}, {"stage": "start", "fit": _Fit([0.2, 0.9], 1.0)},
            {"stage": "start", "fit": _Fit([0.51, 0.495], 2.5)}, {"stage": "polish", "fit": _Fit([0.2, 0.905], 0.9)}]
    got = C.minima(pr, runs)
    assert [m["cost"] for m in got] == [0.9, 2.5]
    assert got[0]["stages"] == ["start 2", "polish 4"] and got[1]["stages"] == ["start 1", "start 3"]
    assert got[1]["parameters"] == {"a": 0.51, "b": 0.495}


# -- uncertainty and starts ------------------------------------------------------------------------------
class _P:
    def __init__(self, free):
        self.free = free


def test_uncertainty_closed_form_and_undetermined_parameters():
    free = [C.FreeParameter("a", 0.0, 2.0, False, "1"), C.FreeParameter("b", 0.0, 2.0, False, "1"),
            C.FreeParameter("c", 0.0, 2.0, False, "1")]
    J = np.array([[4.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    got, _ = C._uncertainty(_P(free), np.array([0.5, 0.5, 0.5]), J)
    assert got[0]["sigma_u"] == pytest.approx(0.25) and got[0]["uncertainty"] == pytest.approx(0.5)   # (dv/du = 2)
    assert got[0]["determined"] is True
    assert got[1]["sigma_u"] == pytest.approx(1.0) and got[1]["determined"] is False   # spans more than half its bounds
    assert got[2]["moves_targets"] is False and got[2]["uncertainty"] is None and got[2]["determined"] is False


def test_starts_are_seeded_begin_at_the_base_point_and_screening_keeps_the_best():
    pr = C.Problem([], C.parse_free("drive.t_rev,arm.zeta_x", "ramp"), base_names(), None)
    a, b, c = (C._starts(pr, 4, s)[0] for s in (0, 0, 1))
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and not np.array_equal(a[1], c[1])
    assert pr.free[0].value(a[0][0]) == pytest.approx(0.1) and pr.free[1].value(a[0][1]) == pytest.approx(0.03)

    class Quadratic:   # a stand-in for the residuals: cost = |u - (0.2, 0.7)|^2 / 2
        free = pr.free
        base = pr.base

        @staticmethod
        def residuals_many(points):
            return [np.asarray(u) - np.array([0.2, 0.7]) for u in points]

    starts, screened = C._starts(Quadratic, 3, 0, screen=16)
    costs = [c for _, c in screened]
    assert len(screened) == 16 and costs == sorted(costs)
    assert np.array_equal(starts[1], screened[0][0]) and np.array_equal(starts[2], screened[1][0])
    assert costs[0] < 0.05                      # 16 hypercube points: one lands near the minimum


def test_mu_0_above_mu_s_is_capped():
    pr = C.Problem([], C.parse_free("contact.stribeck_ratio", "ramp"), base_names(), None)
    names = pr.names_at([1.0])            # ratio 2: mu_0 = 0.6 > mu_s = 0.36
    assert names["contact.stribeck_ratio"] == pytest.approx(1.2) and pr.clamped == 1


# -- fits ----------------------------------------------------------------------------------------------
def _synthetic(names, quantities, t_end=3.0):
    """The model's own values at ``names`` as targets (weights 10 / 20)."""
    targets = [C.Target(q, d, 1.0 if C.QUANTITIES[q].kind == "magnitude" else 0.0, 1.0, "synthetic") for q, d in quantities]
    pr = C.Problem(targets, [], names, SM.CoreRuns(1), t_end=t_end)
    values, msg = pr.model_values([[]])[0]
    assert values is not None, msg
    return [C.Target(t.quantity, t.direction, v, C.PAPER_WEIGHTS[t.kind], "synthetic") for t, v in zip(targets, values)]


def test_a_seeded_fit_recovers_a_known_reversal_time():
    truth = base_names(**{"drive.t_rev": 0.05})
    targets = _synthetic(truth, [("peak_acceleration", "x"), ("peak_acceleration", "y"),
                                 ("peak_acceleration_shaped", "x"), ("spectral_peak_change", "x")])
    free = C.parse_free("drive.t_rev=0.03:0.08", "ramp")
    # the peaks are rough in t_rev (stick-slip): from the base point alone (0.1 s, clipped to 0.08) the fit
    # stops in a local minimum; the seeded second start finds the basin and the polish finishes
    doc = C.calibrate(targets, free, base_names(), run_batch=SM.CoreRuns(1), starts=2, seed=0, max_evals=12, t_end=3.0)
    p = doc["parameters"]["drive.t_rev"]
    assert doc["converged"] is True
    assert p["value"] == pytest.approx(0.05, rel=2e-3)
    assert p["determined"] is True and 0 < p["uncertainty"] < 0.005
    assert all(abs(r["residual"]) < 0.05 for r in doc["targets"])
    assert [s["stage"] for s in doc["fit"]["starts"]] == ["start", "start", "polish"]
    assert doc["fit"]["starts"][0]["start"]["drive.t_rev"] == pytest.approx(0.08)   # the base point first
    assert doc["fit"]["starts"][0]["cost"] > 1.0                                      # ... a local minimum
    again = C.calibrate(targets, free, base_names(), run_batch=SM.CoreRuns(1), starts=2, seed=0, max_evals=12, t_end=3.0)
    assert again["parameters"] == doc["parameters"]                   # seeded: reproducible


def _measured(tmp_path, t_rev, quantity):
    spec = SM.make_spec(base_names(**{"drive.t_rev": t_rev}), "none", t_end=3.0)
    res = SM.CoreRuns(1)([spec])[0]
    _trace_file(tmp_path / "measured.csv", res["time"], res["blade.ax"])
    return C.read_targets(write(tmp_path / "t.csv", f"quantity,direction,value,weight\n{quantity},x,measured.csv,1\n"))


def test_a_time_fit_to_a_trace_recovers_the_reversal_time(tmp_path):
    targets = _measured(tmp_path, 0.04, "trace_time")
    doc = C.calibrate(targets, C.parse_free("drive.t_rev=0.025:0.07", "ramp"), base_names(**{"drive.t_rev": 0.043}),
                      run_batch=SM.CoreRuns(1), starts=1, seed=0, max_evals=12, t_end=3.0)
    assert doc["parameters"]["drive.t_rev"]["value"] == pytest.approx(0.04, rel=2e-3)
    assert doc["targets"][0]["target"] == str(tmp_path / "measured.csv") and doc["targets"][0]["residual"] < 1e-2


def test_a_spectrum_target_is_zero_at_its_own_trace_and_grows_away(tmp_path):
    targets = _measured(tmp_path, 0.04, "trace_spectrum")
    free = C.parse_free("drive.t_rev=0.025:0.07", "ramp")
    pr = C.Problem(targets, free, base_names(), SM.CoreRuns(1), t_end=3.0)
    cost = [float(np.sum(r ** 2)) for r in pr.residuals_many([[free[0].u(v)] for v in (0.036, 0.04, 0.045)])]
    assert cost[1] == 0.0 and cost[0] > 0.05 and cost[2] > 0.05
    assert np.size(pr.residual_vector(None)) == C._trace_len(targets[0])   # a failed run: every bin penalised


def test_a_parameter_the_targets_do_not_see_is_warned_and_a_cut_fit_is_not_converged(monkeypatch):
    targets = [C.Target("peak_acceleration", "x", 12.0, 10.0, "t")]
    free = C.parse_free("drive.t_rev=0.05:0.2,contact.N_hi_frac=0.002:0.004", "ramp")
    profiles = C.profile_intervals

    def lower_on_t_rev(*a, **k):  # as if drive.t_rev's profile had passed below the best
        out = profiles(*a, **k)
        out["drive.t_rev"]["below_best"] = [0.125, 0.0]
        return out

    monkeypatch.setattr(C, "profile_intervals", lower_on_t_rev)
    doc = C.calibrate(targets, free, base_names(), run_batch=SM.CoreRuns(1), starts=1, max_evals=1, t_end=3.0)
    assert any(w.startswith("drive.t_rev: its profile reaches cost 0 at drive.t_rev = 0.125") and
               "--set drive.t_rev=0.125" in w for w in doc["warnings"]), doc["warnings"]
    assert doc["converged"] is False
    assert any(w.startswith("the fit did not converge") for w in doc["warnings"])
    w = doc["parameters"]["contact.N_hi_frac"].get("warning", "")
    assert w.startswith("contact.N_hi_frac moves no target") or "is not determined by the targets" in w
    assert doc["parameters"]["drive.t_rev"]["value"] > 0               # the best point is still written


def test_the_fmus_confirm_the_in_process_point(built_fmus):
    targets = [C.Target("peak_acceleration", "x", 10.0, 10.0, "t"), C.Target("spectral_peak_change", "x", -0.2, 20.0, "t")]
    free = C.parse_free("drive.t_rev=0.05:0.2", "ramp")
    doc = C.calibrate(targets, free, base_names(), run_batch=SM.CoreRuns(1), starts=1, max_evals=3, t_end=3.0)
    fr = C.FmuRuns(built_fmus["wiper"], built_fmus["shaper"])
    try:
        conf = C.confirm(doc, targets, free, base_names(), fr, full_t_end=4.0)
    finally:
        fr.close()
    assert conf["max_difference"] < C.CONFIRM_TOL
    assert [r["difference_is"] for r in conf["short_runs"]] == ["relative", "absolute"]
    assert conf["full_run"]["x"]["peak_acceleration"] == pytest.approx(doc["targets"][0]["model"], rel=1e-6)


# -- the command line -------------------------------------------------------------------------------------
def test_calibrate_command_writes_calibration_json(tmp_path, capsys):
    f = write(tmp_path / "t.csv", "quantity,direction,value,weight\npeak_acceleration,x,12,10\n"
                                  "peak_acceleration,y,2.5,1\n")
    out = tmp_path / "cal"
    sets = [a for k, v in RAMP_FIXED.items() for a in ("--set", f"{k}={v}")]
    rc = cli.main(["calibrate", "--target", str(f), "--free", "drive.t_rev=0.05:0.2", *sets,
                   "--starts", "1", "--max-evals", "6", "--t-end", "3",
                   "--workers", "1", "--no-confirm", "--out", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    doc = json.loads((out / "calibration.json").read_text())
    assert {"parameters", "targets", "converged"} <= set(doc)
    assert doc["targets"][0]["target"] == 12 and doc["targets"][0]["model"] == pytest.approx(12, rel=0.05)
    assert doc["fit"]["command"].startswith("wiper-cosim calibrate --target ") and "--set drive.model=ramp" in doc["fit"]["command"]
    assert (out / "calibration.png").is_file() and "drive.t_rev = " in cap.out


@pytest.mark.parametrize("argv, message", [
    (["--target", "{d}/nope.csv"], "{d}/nope.csv: cannot read the target file"),
    (["--target", "{d}/bad.csv"], "{d}/bad.csv, row 2, column quantity: 'peak' is not a target quantity"),
    (["--target", "paper", "--free", "contact.muu"], "--free 'contact.muu': 'contact.muu' is not a model parameter"),
    (["--target", "paper", "--free", "contact.mu_s=0:1"], "--free 'contact.mu_s=0:1': bounds [0, 1] are outside the range"),
    (["--target", "paper", "--set", "drive.model=servo", "--free", "drive.t_rev"],
     "--free 'drive.t_rev': drive.t_rev has no effect with drive.model = 'servo'"),
    (["--target", "paper", "--set", "contact.mu_s=9"], "contact.mu_s = 9.0 is not allowed"),
    (["--target", "paper", "--starts", "0"], "--starts 0 is not allowed: must be an integer >= 1"),
    (["--target", "paper", "--screen", "-1"], "--screen -1 is not allowed: must be an integer >= 0"),
    (["--target", "paper", "--t-end", "2"], "--t-end 2.0 is not allowed: must be >= 3 s"),
    (["--target", "paper", "--free", "drive.t_rev,contact.mu_s,contact.stribeck_ratio,contact.v_s,arm.zeta_x,"
      "contact.zeta_n"], "--free names 6 parameters for 6 targets (paper): a fit needs fewer free parameters than "
                         "targets"),
])
def test_calibrate_bad_input_exits_2_naming_it(argv, message, tmp_path, capsys):
    write(tmp_path / "bad.csv", "quantity,direction,value,weight\npeak,x,1,1\n")
    argv = [a.format(d=tmp_path) for a in argv]
    rc = cli.main(["calibrate", "--out", str(tmp_path / "cal"), "--no-confirm", "--workers", "1"] + argv)
    err = capsys.readouterr().err
    assert rc == 2
    assert message.format(d=tmp_path) in err, err
    assert not (tmp_path / "cal").exists()
