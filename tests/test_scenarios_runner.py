"""Resolving scenarios (validation before any FMU, shaper tuning), the in-process loop, sweeps."""
import numpy as np
import pytest

from scenarios import runner, schema
from scenarios.sweep import BackendSpec, run_many


def short(name, *extra, t_end=1.0):
    return schema.load_scenario(name, [f"time.t_end={t_end}", *extra])


def test_bad_parameters_and_shaper_are_refused_before_running():
    with pytest.raises(schema.ScenarioError, match=r"baseline.toml: \[parameters\] mu_s .* must be >= mu_0 .* set contact.mu_s >= 0.548333 too"):
        runner.resolve(short("baseline", "contact.mu=0.5"))
    with pytest.raises(schema.ScenarioError, match=r"\[shaper\] zeta = 0.7 is not allowed"):
        runner.resolve(short("shaped_ei", "shaper.tuning='fixed'", "shaper.zeta=0.7"))
    with pytest.raises(schema.ScenarioError, match=r"\[shaper\] option bogus"):
        runner.resolve(short("shaped_zv", "shaper.options.bogus=1"))


def test_modal_tuning_records_the_stick_mode():
    spec = runner.resolve(short("shaped_zv"))
    info = dict(spec.shaper.tuning_info)
    assert spec.shaper.tuning == "modal" and info["mode"] == "x"
    assert info["f_undamped_hz"] == pytest.approx(92.72, rel=1e-6)
    assert spec.shaper.f_hz == pytest.approx(info["f_natural_hz"])
    assert sum(spec.shaper.amplitudes) == pytest.approx(1.0)
    assert spec.shaper.duration == pytest.approx(0.5 / (spec.shaper.f_hz * np.sqrt(1 - spec.shaper.zeta**2)))
    two = runner.resolve(short("shaped_zv", "shaper.mode='xy'"))
    assert two.shaper.f2_hz == pytest.approx(dict(two.shaper.tuning_info)["second_f_natural_hz"])
    assert len(two.shaper.amplitudes) == 4


def test_fixed_tuning_uses_the_file_values():
    spec = runner.resolve(short("shaped_zvd", "shaper.tuning='fixed'", "shaper.f_hz=90.0", "shaper.zeta=0.05"))
    assert (spec.shaper.f_hz, spec.shaper.zeta, spec.shaper.tuning) == (90.0, 0.05, "fixed")
    assert len(spec.shaper.amplitudes) == 3


def test_identify_tuning_finds_the_ringing_mode():
    sc = short("shaped_zv_identified", t_end=2.0)
    spec = runner.resolve_scenario(sc, runner.InProcess())
    info = dict(spec.shaper.tuning_info)
    assert spec.shaper.tuning == "identify" and info["signal"] == "highpass(blade.x - drive.x)"
    # the lip slips backwards after the first reversal: the decay rings at the linearised slip
    # mode (s = -1, 85.00 Hz damped, 2.7 % damping of the arm alone); identified 84.80 Hz,
    # zeta 0.062 (v2: the lip tip's damper c_t acts in slip and adds damping)
    from wiper_model import WiperParameters, modal_analysis

    slip = modal_analysis(WiperParameters(), "slip", -1)
    assert spec.shaper.f_hz == pytest.approx(slip.f_damped_hz[0], abs=0.5)
    assert 0.02 < spec.shaper.zeta < 0.08
    with pytest.raises(schema.ScenarioError, match="needs an identification run"):
        runner.resolve(sc)


def test_study_resolves_every_value_and_method_with_linked_parameters():
    sc = short("friction")
    specs = runner.resolve_study(sc)
    assert len(specs) == 2 * len(sc.sweep["values"])
    s = specs[-1]
    p = dict(s.parameters)
    assert p["contact.mu"] == 0.56 and p["contact.mu_s"] == pytest.approx(0.329 / 0.30 * 0.56)
    assert dict(s.label) == {"contact.mu": 0.56, "method": "zv"}
    assert specs[0].shaper.method == "none" and specs[1].shaper.method == "zv"


def test_in_process_run_records_the_loop_convention():
    spec = runner.resolve(short("baseline", t_end=0.5))
    res = runner.InProcess().run(spec)
    c = res.columns
    assert list(c)[:3] == ["time", "command.u", "drive.v_cmd"]
    assert c["time"].size == spec.n_steps + 1
    assert c["command.u"][0] == 0.0 and c["command.u"][1] == 0.25
    np.testing.assert_array_equal(c["command.u"], c["drive.v_cmd"])  # unshaped
    assert res.metrics["noise"]["x"]["peak_abs_accel"] >= res.metrics["noise"]["x"]["peak_abs_accel_sampled"]


def test_shaped_run_reduces_residual_vibration_with_the_ideal_drive():
    un = runner.InProcess().run(runner.resolve(short("ideal_baseline", t_end=2.0)))
    sh = runner.InProcess().run(runner.resolve(short("ideal_zv", t_end=2.0)))
    rx_un = un.metrics["vibration"]["x"]["residual_mean_m"]
    rx_sh = sh.metrics["vibration"]["x"]["residual_mean_m"]
    assert rx_sh < 0.5 * rx_un
    assert sh.metrics["noise"]["x"]["peak_abs_accel"] < un.metrics["noise"]["x"]["peak_abs_accel"]


def test_sweep_results_do_not_depend_on_the_number_of_workers():
    specs = runner.resolve_study(schema.load_scenario(
        "arm_force", ["time.t_end=0.3", "sweep.values=[4.7, 8.3, 10.5]"]))
    b = BackendSpec("in-process")
    one = run_many(specs, b, workers=1, keep=())
    two = run_many(specs, b, workers=2, keep=())
    assert [r.spec.name for r in one] == [s.name for s in specs] == [r.spec.name for r in two]
    assert [r.metrics for r in one] == [r.metrics for r in two]


# -- identify first, then resolve: prepare / complete -------------------------------------------
def test_prepare_returns_the_specs_or_none_when_identification_must_run_first():
    sc = short("shaped_zv")
    assert [s.name for s in runner.prepare(sc)] == ["shaped_zv"] and not runner.needs_identification(sc)
    ident = short("shaped_zv_identified", t_end=2.2)
    assert runner.needs_identification(ident) and runner.prepare(ident) is None
    spec, = runner.complete(ident, None, runner.InProcess())
    assert spec.shaper.tuning == "identify" and spec == runner.resolve_scenario(ident)
    assert runner.complete(sc, ["given"], None) == ["given"]  # nothing to identify: no backend used


def test_prepare_checks_all_but_the_identified_mode_before_any_run():
    with pytest.raises(schema.ScenarioError, match=r"\[parameters\]"):
        runner.prepare(short("shaped_zv_identified", "contact.mu=0.5"))
    with pytest.raises(schema.ScenarioError, match=r"\[shaper\] option bogus"):
        runner.prepare(short("shaped_zv_identified", "shaper.options.bogus=1"))
    # the file's f_hz/zeta are not used with identify tuning: they cannot refuse the scenario
    assert runner.prepare(short("shaped_zv_identified", "shaper.method='ei'", "shaper.zeta=0.9")) is None


def test_a_study_needs_identification_only_for_shaped_methods():
    sc = short("arm_force", "shaper.tuning='identify'", "sweep.methods=['none']")
    assert not runner.needs_identification(sc) and len(runner.prepare(sc)) == len(sc.sweep["values"])


# -- outcomes: a failed run is data ----------------------------------------------------------------
def fail_at(monkeypatch, bad_value):
    """InProcess.run fails with a CoSimError for the specs labelled arm.F0 = ``bad_value``."""
    from scenarios.master import CoSimError

    real = runner.InProcess.run

    def run(self, spec, progress=False):
        if dict(spec.label).get("arm.F0") == bad_value:
            raise CoSimError(f"planted failure at arm.F0 = {bad_value}", time=0.1)
        return real(self, spec, progress)

    monkeypatch.setattr(runner.InProcess, "run", run)


def test_run_many_records_a_failed_run_and_runs_the_rest(monkeypatch):
    from scenarios.master import CoSimError
    from scenarios.spec import RUN_FAILED

    specs = runner.resolve_study(short("arm_force", "sweep.values=[4.7, 5.8, 8.3]", "sweep.methods=['none']", t_end=0.3))
    fail_at(monkeypatch, 5.8)
    b = BackendSpec("in-process")
    with pytest.raises(CoSimError, match="planted failure"):
        run_many(specs, b, workers=1)
    seen = []
    res = run_many(specs, b, workers=1, keep=(), on_error="record", on_result=lambda i, r: seen.append(i))
    assert [r.success for r in res] == [True, False, True] and seen == [0, 1, 2]
    bad = res[1]
    assert bad.status == RUN_FAILED and bad.message == "planted failure at arm.F0 = 5.8"
    assert bad.columns == {} and bad.metrics == {} and bad.spec is specs[1]
    assert res[0].status == 0 and res[0].message == "the run reached t_end" and res[2].metrics
    with pytest.raises(ValueError, match="on_error = 'skip' is not allowed"):
        run_many(specs, b, on_error="skip")


def test_sweep_with_a_failing_point_writes_the_others_and_exits_3_naming_it(tmp_path, capsys, monkeypatch):
    import json

    from scenarios import cli

    fail_at(monkeypatch, 5.8)
    d = tmp_path / "sw"
    rc = cli.main(["sweep", "baseline", "--in-process", "--param", "arm.F0", "--values", "4.7,5.8,8.3",
                   "--set", "time.t_end=0.3", "--workers", "1", "--out", str(d)])
    err = capsys.readouterr().err
    assert rc == 3
    assert "wiper-cosim: co-simulation failed: baseline[arm.F0=5.8,none]: planted failure at arm.F0 = 5.8" in err
    assert "1 run(s) failed; the others were written" in err
    lines = (d / "sweep.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith('"arm.F0","method","peak_accel_x"')
    assert lines[2].startswith('5.8,"none",,') and lines[1].split(",")[2] and lines[3].split(",")[2]
    assert len(lines[2].split(",")) == len(lines[1].split(","))
    runs = json.loads((d / "sweep.json").read_text())["runs"]
    assert [r.get("status") for r in runs] == [0, -1, 0]  # every point has its status (0 done, -1 failed)
    assert runs[1]["message"].startswith("planted failure") and runs[0]["metrics"]["noise"]
