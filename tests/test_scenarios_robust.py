"""``wiper-cosim robust``: the study file's checks (exit 2 naming the key), seeded draws, failed
samples recorded, the summary, the recommendation and the files."""
import csv
import json
import math

import numpy as np
import pytest

from scenarios import cli
from scenarios import metrics as M
from scenarios import robust as R

SMALL = """
[study]
samples = 6
families = ["none", "zv", "zvd"]
[time]
t_end = 0.8
[command]
stroke_s = 0.4
"""


def write(tmp_path, text, name="study.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def run_cli(args, capsys):
    rc = cli.main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


# -- the study file ----------------------------------------------------------------------------------
def test_the_default_study_is_the_documented_one():
    spec = R.load_spec()
    from shaper import SHAPERS

    assert spec.families == tuple(SHAPERS) and len(spec.families) == 9
    assert spec.samples == 200 and spec.seed == 15 and spec.metric == "residual_x_m" and spec.threshold == 3e-4
    keys = [d.key for d in spec.distributions]
    assert keys == ["arm.F0", "contact.angle", "contact.mu", "drive.t_rev", "mode.f_error", "contact.mu_s"]
    assert dict(spec.parameters) == {"drive.model": "ramp"}
    assert spec.reversal_times() == [1.0, 2.0]


@pytest.mark.parametrize("text, match", [
    ('[distributions]\n"arm.F0" = { dist = "gauss", lo = 1, hi = 2 }',
     r'distributions."arm.F0".dist = \'gauss\' is not allowed: must be one of uniform, loguniform, normal'),
    ('[distributions]\n"arm.F0" = { dist = "uniform", lo = 5, hi = 2 }',
     r'distributions."arm.F0".hi = 2.0 is below lo = 5.0: a width must be >= 0'),
    ('[distributions]\n"contact.mu" = { dist = "normal", mean = 0.3, sd = -0.1 }',
     r'distributions."contact.mu".sd = -0.1 is not allowed: a width must be >= 0'),
    ('[distributions]\n"arm.F0" = { dist = "uniform", lo = 0.01, hi = 2 }',
     r'distributions."arm.F0".lo = 0.01 is outside the range of arm.F0: must be within \[0.1, 100\]'),
    ('[distributions]\n"contact.angle" = { dist = "normal", mean = 10, sd = 1, hi = 50 }',
     r'distributions."contact.angle".hi = 50.0 is outside the range of contact.angle'),
    ('[distributions]\n"mode.f_error" = { dist = "fixed", value = 0.9 }',
     r'distributions."mode.f_error".value = 0.9 is outside the range of mode.f_error: must be within \[-0.5, 0.5\]'),
    ('[distributions]\n"arm.F1" = { dist = "fixed", value = 1 }', r'key distributions."arm.F1" is not known'),
    ('[distributions]\n"arm.F0" = { dist = "uniform", lo = 1, hi = 2, sd = 1 }',
     r'key distributions."arm.F0".sd is not known for dist = \'uniform\''),
    ('[distributions]\n"arm.F0" = { dist = "uniform", lo = 1 }', r'distributions."arm.F0".hi is missing'),
    ('[distributions]\n"contact.mu_s" = { dist = "uniform", lo = 1.2, hi = 1.5, of = "contact.mu" }',
     r'distributions."contact.mu_s".of = \'contact.mu\' is not allowed: must be another drawn key'),
    ('[distributions]\n"contact.mu" = { dist = "uniform", lo = 0.5, hi = 1.0 }\n'
     '"contact.mu_s" = { dist = "uniform", lo = 1.2, hi = 3.0, of = "contact.mu" }',
     r'distributions."contact.mu_s".hi gives contact.mu_s = 3.0 \(times contact.mu\), outside its range'),
    ('[distributions]\n"drive.t_rev" = { dist = "loguniform", lo = 0, hi = 0.1 }',
     r'distributions."drive.t_rev".lo = 0.0 is not allowed: loguniform needs lo > 0'),
    ('[study]\nsamples = 0', r"study.samples = 0 is not allowed: must be a whole number >= 1 and <= 1e\+06"),
    ('[study]\nsamples = 2000000', r"study.samples = 2000000 is not allowed"),
    ('[study]\nmetric = "loudness"', r"study.metric = 'loudness' is not allowed"),
    ('[study]\nfamilies = ["zv", "bogus"]', r"study.families = .* is not allowed"),
    ('[study]\ncolour = 1', r"key study.colour is not known"),
    ('[bogus]\nx = 1', r"table \[bogus\] is not known"),
    ('[time]\nt_end = 0.5', r"time.t_end = 0.5 is not allowed: must be beyond the first reversal"),
    ('[parameters]\n"arm.F0" = -1', r"\[parameters\] arm.F0 = -1.0 is not allowed"),
    ('[shaper]\noptions = { vtil = 0.05 }', r"key shaper.options.vtil is not known"),
])
def test_bad_study_files_exit_2_naming_the_key(tmp_path, capsys, text, match):
    import re

    p = write(tmp_path, text)
    rc, out, err = run_cli(["robust", "--spec", str(p), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2, err
    assert re.search(match, err), err
    assert err.startswith(f"wiper-cosim: {p}: ") or "[parameters]" in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("n", ["0", "-3", "1000001"])
def test_samples_out_of_range_exit_2_naming_the_option(tmp_path, capsys, n):
    rc, _, err = run_cli(["robust", "--samples", n, "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and f"--samples = {n} is not allowed: must be a whole number >= 1 and <= 1e+06" in err


def test_draws_are_seeded_and_within_their_bounds():
    spec = R.load_spec(samples=500)
    a, b = R.draw(spec), R.draw(spec)
    for k in a:
        assert np.array_equal(a[k], b[k])
    assert 1.3 <= a["arm.F0"].min() and a["arm.F0"].max() <= 10.5
    assert np.all(a["contact.mu_s"] >= 1.2 * a["contact.mu"] * (1 - 1e-12))
    assert np.all(a["contact.mu_s"] <= 1.5 * a["contact.mu"] * (1 + 1e-12))
    assert 0.002 <= a["drive.t_rev"].min() and a["drive.t_rev"].max() <= 0.05
    e = a["mode.f_error"]
    assert -0.15 <= e.min() and e.max() <= 0.15 and abs(e.mean()) < 0.01 and 0.04 < e.std() < 0.055
    other = R.parse_spec({**_doc(), "study": {"seed": 16}}, "x")
    assert not np.array_equal(R.draw(other)["arm.F0"][:10], a["arm.F0"][:10])


def _doc():
    import tomllib

    return tomllib.loads(R.DEFAULT_SPEC.read_text())


def test_the_frequency_error_moves_the_plant_not_the_shaper():
    spec = R.parse_spec(_doc(), "x")
    p = R.sample_parameters(spec, {"mode.f_error": 0.1, "arm.F0": 5.0})
    assert p.f_stick_x_hz == pytest.approx(92.72 * 1.1) and p.f_stick_y_hz == pytest.approx(128.2 * 1.1)
    assert p.F0 == 5.0 and p.drive_model == "ramp"
    d = R.design_shapers(spec)
    assert d["zv"].f_hz == pytest.approx(92.72, rel=1e-3) and d["none"].command.taps == ()


# -- the study ---------------------------------------------------------------------------------------
def test_a_small_study_writes_its_files_and_records_refused_samples(tmp_path, capsys):
    # mu_s drawn on its own: some sets have mu_s < mu_0 = stribeck_ratio mu (1.0967 mu), which the model refuses
    p = write(tmp_path, SMALL + """
[distributions]
"arm.F0" = { dist = "uniform", lo = 2.0, hi = 9.0 }
"contact.mu" = { dist = "uniform", lo = 0.2, hi = 0.5 }
"contact.mu_s" = { dist = "uniform", lo = 0.3, hi = 0.6 }
"drive.t_rev" = { dist = "fixed", value = 0.004 }
""")
    out = tmp_path / "o"
    rc, text, err = run_cli(["robust", "--spec", str(p), "--out", str(out), "--no-progress"], capsys)
    assert rc == 0, err
    rows = list(csv.DictReader((out / "robust.csv").open()))
    assert len(rows) == 6 * 3 and [r["shaper"] for r in rows[:3]] == ["none", "zv", "zvd"]
    failed = [r for r in rows if r["status"] == "failed"]
    ok = [r for r in rows if r["status"] == "ok"]
    assert failed and ok, "the draw should hold refused and accepted sets"
    assert all("parameters refused: mu_s (contact.mu_s)" in r["message"] for r in failed)
    assert all(r["residual_x_m"] == "" for r in failed)
    for r in ok:
        assert float(r["contact.mu_s"]) >= 0.329 / 0.30 * float(r["contact.mu"]) * (1 - 1e-12)
        assert r["shaper"] != "none" or float(r["residual_ratio_x"]) == 1.0
    n_failed = len({r["sample"] for r in failed})
    assert f"{n_failed} sample(s) failed" in err
    doc = json.loads((out / "summary.json").read_text())
    assert doc["failed_samples"] == n_failed and doc["recommendation"]["threshold"] == 3e-4
    assert [s["shaper"] for s in doc["summary"]] == ["none", "zv", "zvd"]
    assert (out / "robust.png").stat().st_size > 10000 and (out / "summary.csv").is_file()
    assert "recommendation:" in text


def test_results_are_deterministic_and_the_metrics_are_the_runners(tmp_path):
    spec = R.parse_spec({**_doc(), **{k: v for k, v in __import__("tomllib").loads(SMALL).items()}}, "small")
    a, b = R.run_study(spec), R.run_study(spec, threads=1)
    assert a.rows == b.rows
    # the batched residual is scenarios.metrics.residual_vibration of each run
    from wiper_model.engine import run_many

    i, fam = 2, "zvd"
    vals = R.draw(spec)
    p = R.sample_parameters(spec, {k: vals[k][i] for k in vals})
    d = R.design_shapers(spec)[fam]
    res = run_many([p], d.command, t_end=spec.t_end, dt=spec.dt, record=("blade.x", "drive.x"))
    x = res.signals["blade.x"][0] - res.signals["drive.x"][0]
    want = np.nanmax(M.residual_vibration(res.time, x, spec.reversal_times(), d.duration_s, spec.highpass_hz))
    row = next(r for r in a.rows if r["sample"] == i and r["shaper"] == fam)
    assert row["residual_x_m"] == pytest.approx(want, rel=1e-12)
    assert row["peak_ax"] == res.ax_peak[0] and row["n_jump"] == res.n_jump[0]


def test_summary_and_recommendation():
    rows = []
    for s, vals in (("none", [10.0, 11.0, 12.0]), ("a", [1.0, 2.0, 9.0]), ("b", [1.0, 1.5, 2.0])):
        for k, v in enumerate(vals):
            rows.append({"sample": k, "shaper": s, "status": "ok", "residual_x_m": v, "residual_ratio_x": 1.0,
                         "residual_y_m": v, "peak_ax": v, "peak_ay": v})
    rows.append({"sample": 3, "shaper": "a", "status": "failed", "message": "x"})
    designs = {"none": R.Design("none", 1, 0, (1,), (0,), 0.0, None), "a": R.Design("a", 1, 0, (1,), (0,), 0.01, None),
               "b": R.Design("b", 1, 0, (1,), (0,), 0.02, None)}
    summary = R.summarise(rows, designs)
    a = summary[1]
    assert a["samples_ok"] == 3 and a["samples_failed"] == 1
    assert a["residual_x_m_median"] == 2.0 and a["residual_x_m_worst"] == 9.0
    assert a["residual_x_m_p95"] == pytest.approx(np.percentile([1.0, 2.0, 9.0], 95))
    rec = R.recommend(summary, 3.0, "residual_x_m")
    assert rec["shaper"] == "b" and rec["duration_s"] == 0.02      # a's 95th percentile is 8.3
    assert R.recommend(summary, 9.0, "residual_x_m")["shaper"] == "a"   # the shorter one qualifies
    none = R.recommend(summary, 0.5, "residual_x_m")
    assert none["shaper"] is None and none["best"] == "b" and "no shaper keeps" in none["text"]


def test_the_figure_is_returned_not_saved(tmp_path):
    from scenarios.robust_plots import plot_robust

    rows = [{"shaper": s, "status": "ok", "duration_s": d, "residual_x_m": v}
            for s, d in (("none", 0.0), ("zv", 0.005)) for v in (1e-4, 2e-4, 3e-4)]
    fig = plot_robust(rows, "residual_x_m", 2.5e-4, "zv")
    assert fig.axes[0].get_xlabel() == "shaper duration (ms)" and not list(tmp_path.iterdir())
    assert math.isclose(fig.axes[0].lines[0].get_ydata()[1], 200.0)
