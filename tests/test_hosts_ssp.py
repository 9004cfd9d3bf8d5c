"""``WiperSystem.ssp``: the SSP 1.0 package of the coupled system (scenarios/ssp.py).

Validated against the SSP 1.0 XSDs fmpy ships and against the FMUs inside it; every error
path of the writer and of the validator; reproducible bytes; the ``export-ssp`` command."""
import argparse
import io
import zipfile

import pytest

from scenarios import master, runner, schema, ssp


@pytest.fixture(scope="module")
def fmus(built_fmus):
    return built_fmus


@pytest.fixture(scope="module")
def exported(fmus, tmp_path_factory):
    d = tmp_path_factory.mktemp("ssp")
    return {name: ssp.export_scenario(d / f"{name}.ssp", name, fmus["wiper"], fmus["shaper"])
            for name in ("baseline", "shaped_zvd")}


def spec_of(name, *over):
    return runner.resolve_scenario(schema.load_scenario(name, list(over)))


def rewrite(src, dst, name, edit):
    """Copy the archive ``src`` to ``dst`` with entry ``name`` replaced by ``edit(bytes)``."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            zout.writestr(item, edit(data) if item.filename == name else data)
    return dst


def ssd_of(path):
    with zipfile.ZipFile(path) as zf:
        return zf.read("SystemStructure.ssd").decode()


# -- the package --------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["baseline", "shaped_zvd"])
def test_exported_package_is_valid(exported, name):
    assert ssp.validate_ssp(exported[name]) == []


def test_package_layout_and_content(exported, fmus):
    path = exported["shaped_zvd"]
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/InputShaper.fmu",
                                         "resources/WiperDynamics.fmu", "resources/shaper.ssv",
                                         "resources/wiper.ssv"]
        # the FMUs go in unchanged (and stored, not compressed again)
        assert zf.read("resources/WiperDynamics.fmu") == fmus["wiper"].read_bytes()
        assert zf.getinfo("resources/InputShaper.fmu").compress_type == zipfile.ZIP_STORED
    text = ssd_of(path)
    # the one connection, connector units, the default experiment with libcosim's step annotation
    assert ('<ssd:Connection startElement="shaper" startConnector="y" endElement="wiper" '
            'endConnector="drive.v_cmd"') in text
    assert '<ssd:Connector name="drive.v_cmd" kind="input"' in text
    assert '<ssc:Real unit="m/s2" />' in text and '<ssc:Unit name="m/s2">' in text
    assert '<ssd:DefaultExperiment startTime="0.0" stopTime="20.0">' in text
    assert '<osp:FixedStepAlgorithm baseStepSize="0.001" />' in text


def test_parameter_sets_are_the_resolved_scenario(exported):
    spec = spec_of("shaped_zvd")
    got = ssp.read_ssp_parameters(exported["shaped_zvd"])
    assert got["wiper"] == dict(spec.parameters)
    assert got["shaper"] == master.CoSimulation.shaper_parameters(spec)
    assert got["shaper"]["shaper.method"] == "zvd"
    base = ssp.read_ssp_parameters(exported["baseline"])
    assert base["shaper"]["shaper.method"] == "none"  # the identity: the same system serves the baseline


def test_export_is_reproducible(exported, fmus, tmp_path):
    again = ssp.export_scenario(tmp_path / "again.ssp", "shaped_zvd", fmus["wiper"], fmus["shaper"])
    assert again.read_bytes() == exported["shaped_zvd"].read_bytes()


def test_overrides_reach_the_parameter_set(fmus, tmp_path):
    sc = schema.load_scenario("baseline", ["arm.F0=5.5", "time.t_end=2", "drive.model=ideal"])
    path = ssp.export_scenario(tmp_path / "o.ssp", sc, fmus["wiper"], fmus["shaper"])
    p = ssp.read_ssp_parameters(path)["wiper"]
    assert p["arm.F0"] == 5.5 and p["drive.model"] == "ideal"
    assert 'stopTime="2.0"' in ssd_of(path)


# -- writer errors ------------------------------------------------------------------------
def test_export_refuses_unknown_and_mistyped_parameters(fmus, tmp_path):
    out = tmp_path / "x.ssp"
    good = dict(spec_of("baseline").parameters)
    with pytest.raises(ssp.SSPError, match=r"has no variable 'arm\.F00' \(component wiper\)"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {**good, "arm.F00": 1.0}, {})
    with pytest.raises(ssp.SSPError, match=r"arm\.F0 = 'heavy' is not allowed: must be a finite number"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {"arm.F0": "heavy"}, {})
    with pytest.raises(ssp.SSPError, match=r"arm\.F0 = nan is not allowed"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {"arm.F0": float("nan")}, {})
    with pytest.raises(ssp.SSPError, match=r"drive\.model = 3 is not allowed: must be a string"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {"drive.model": 3}, {})
    with pytest.raises(ssp.SSPError, match=r"blade\.ax has causality 'output'"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {"blade.ax": 1.0}, {})
    assert not out.exists()


def test_export_refuses_bad_times_and_files(fmus, tmp_path):
    out = tmp_path / "x.ssp"
    with pytest.raises(ssp.SSPError, match=r"stop = 0\.0 is not allowed: must be > start"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {}, {}, start=0.0, stop=0.0)
    with pytest.raises(ssp.SSPError, match=r"step = 0 is not allowed"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {}, {}, step=0)
    with pytest.raises(ssp.SSPError, match=r"stop = inf is not allowed"):
        ssp.export_ssp(out, fmus["wiper"], fmus["shaper"], {}, {}, stop=float("inf"))
    with pytest.raises(ssp.SSPError, match="cannot read modelDescription.xml"):
        ssp.export_ssp(out, tmp_path / "missing.fmu", fmus["shaper"], {}, {})
    # swapped FMUs do not fit the system's connection
    with pytest.raises(ssp.SSPError, match="do not fit the system"):
        ssp.export_ssp(out, fmus["shaper"], fmus["wiper"], {}, {})
    assert not out.exists()


def test_export_refuses_a_study(fmus, tmp_path):
    with pytest.raises(schema.ScenarioError, match=r"is a study"):
        ssp.export_scenario(tmp_path / "s.ssp", "friction", fmus["wiper"], fmus["shaper"])


# -- validator ----------------------------------------------------------------------------
def test_validator_reports_schema_violations(exported, tmp_path):
    bad = rewrite(exported["baseline"], tmp_path / "b.ssp", "SystemStructure.ssd",
                  lambda b: b.replace(b'kind="input"', b'kind="sideways"', 1))
    problems = ssp.validate_ssp(bad)
    assert any("SystemStructure.ssd line" in p and "sideways" in p for p in problems), problems


def test_validator_checks_connectors_against_the_fmu(exported, tmp_path):
    bad = rewrite(exported["baseline"], tmp_path / "b.ssp", "SystemStructure.ssd",
                  lambda b: b.replace(b'<ssd:Connector name="blade.ax" kind="output"',
                                      b'<ssd:Connector name="blade.az" kind="output"')
                  .replace(b'<ssd:Connector name="contact.N" kind="output" description="normal contact force of the '
                           b'glass on the lip (0 in flight)">\n            <ssc:Real unit="N" />',
                           b'<ssd:Connector name="contact.N" kind="output" description="normal contact force of the '
                           b'glass on the lip">\n            <ssc:Real unit="m" />'))
    problems = ssp.validate_ssp(bad)
    assert any("connector 'blade.az' is not a variable of resources/WiperDynamics.fmu" in p for p in problems), problems
    assert any("connector 'contact.N' has unit 'm' but the FMU variable has 'N'" in p for p in problems), problems


def test_validator_checks_connections(exported, tmp_path):
    bad = rewrite(exported["baseline"], tmp_path / "b.ssp", "SystemStructure.ssd",
                  lambda b: b.replace(b'endConnector="drive.v_cmd"', b'endConnector="blade.ax"'))
    problems = ssp.validate_ssp(bad)
    assert any("connection shaper.y -> wiper.blade.ax: must go from an output to an input" in p
               for p in problems), problems
    undeclared = rewrite(exported["baseline"], tmp_path / "u.ssp", "SystemStructure.ssd",
                         lambda b: b.replace(b'startConnector="y"', b'startConnector="u"'))
    assert any("connection shaper.u -> wiper.drive.v_cmd: names a connector its component does not declare" in p
               for p in ssp.validate_ssp(undeclared))


def test_validator_checks_parameter_sets(exported, tmp_path):
    bad = rewrite(exported["baseline"], tmp_path / "b.ssp", "resources/wiper.ssv",
                  lambda b: b.replace(b'name="arm.F0"', b'name="arm.F1"').replace(
                      b'<ssv:String value="ramp" />', b'<ssv:Real value="1.0" />'))
    problems = ssp.validate_ssp(bad)
    assert any("parameter 'arm.F1' is not a variable" in p for p in problems), problems
    assert any("parameter 'drive.model' is given as Real but is String" in p for p in problems), problems


def test_validator_checks_the_namespace_prefixes_libcosim_needs(exported, tmp_path):
    def reprefix(b):
        return b.replace(b"ssd:", b"d:").replace(b"xmlns:ssd=", b"xmlns:d=")

    bad = rewrite(exported["baseline"], tmp_path / "b.ssp", "SystemStructure.ssd", reprefix)
    problems = ssp.validate_ssp(bad)
    assert problems and all("prefix 'ssd'" in p for p in problems), problems  # valid XML, wrong prefix


def test_validator_reports_missing_parts(exported, tmp_path):
    assert "not a readable zip archive" in ssp.validate_ssp(tmp_path / "none.ssp")[0]
    empty = tmp_path / "empty.ssp"
    with zipfile.ZipFile(empty, "w") as zf:
        zf.writestr("readme.txt", "x")
    assert ssp.validate_ssp(empty) == [f"{empty}: has no SystemStructure.ssd at the top level"]
    buf = io.BytesIO()
    with zipfile.ZipFile(exported["baseline"]) as zin, zipfile.ZipFile(buf, "w") as zout:
        for item in zin.infolist():
            if item.filename != "resources/InputShaper.fmu":
                zout.writestr(item, zin.read(item))
    missing = tmp_path / "missing.ssp"
    missing.write_bytes(buf.getvalue())
    assert any("component shaper: source 'resources/InputShaper.fmu' is not in the archive" in p
               for p in ssp.validate_ssp(missing))


# -- command line -------------------------------------------------------------------------
def parser():
    p = argparse.ArgumentParser()
    ssp.add_export_ssp_parser(p.add_subparsers(dest="command"))
    return p


def test_cmd_export_ssp(fmus, tmp_path, capsys):
    out = tmp_path / "WiperSystem.ssp"
    args = parser().parse_args(["export-ssp", "--scenario", "shaped_zv", "--fmu-dir", str(fmus["wiper"].parent),
                                "--out", str(out), "--set", "arm.F0=7.0"])
    assert args.func(args) == 0
    assert "valid" in capsys.readouterr().out
    assert ssp.validate_ssp(out) == []
    assert ssp.read_ssp_parameters(out)["wiper"]["arm.F0"] == 7.0


def test_cmd_export_ssp_default_path_is_in_the_fmu_dir(fmus, tmp_path):
    import shutil

    d = tmp_path / "dist"
    d.mkdir()
    for p in fmus.values():
        shutil.copy(p, d)
    args = parser().parse_args(["export-ssp", "--fmu-dir", str(d)])
    assert args.func(args) == 0
    assert (d / "WiperSystem.ssp").is_file()
def test_cli_has_export_ssp(fmus, tmp_path):
    from scenarios import cli

    out = tmp_path / "c.ssp"
    rc = cli.main(["export-ssp", "--fmu-dir", str(fmus["wiper"].parent), "--out", str(out)])
    assert rc == 0 and ssp.validate_ssp(out) == []
    assert cli.main(["export-ssp", "--fmu-dir", str(fmus["wiper"].parent), "--out", str(out),
                     "--set", "arm.F0=-1"]) == 2


# -- fmpy's own SSP runner (issue 14, item 11) -------------------------------------------------
def _square(t, v0=0.25, stroke=1.0):
    return v0 if int(t // stroke) % 2 == 0 else -v0


def test_fmpy_simulate_ssp_runs_the_default_package(exported):
    """fmpy's simulate_ssp used to fail on the package (UnboundLocalError in get_connections:
    shaper.u was a declared, unconnected input). The default form declares no shaper.u connector:
    it runs, and with the package's parameter sets (fmpy does not apply the bindings itself) and a
    held command the wiper follows the command and presses with the set arm force."""
    from fmpy.ssp.simulation import simulate_ssp

    path = exported["shaped_zvd"]
    assert '<ssd:Connector name="u"' not in ssd_of(path) and ssp.validate_ssp(path) == []
    ps, skipped = ssp.fmpy_parameter_set(path, hold_command=0.25)
    assert skipped == ["shaper.shaper.method", "wiper.blade.lip_model", "wiper.drive.model"]
    runs = {}
    for f0 in (8.3, 5.0):
        for p in ps.parameters:
            if p.name == "wiper.arm.F0":
                p.value = f0
        runs[f0] = simulate_ssp(str(path), stop_time=0.5, step_size=1e-3, parameter_set=ps)
    r = runs[8.3]
    assert "wiper.drive.v" in r.dtype.names and len(r) == 500
    assert r["wiper.drive.v"][-1] == pytest.approx(0.25, rel=0.05)  # the 2.5 Hz servo follows the held command
    n_83, n_5 = (float(runs[f]["wiper.contact.N"][-100:].mean()) for f in (8.3, 5.0))
    assert n_5 < n_83 and n_5 / n_83 == pytest.approx(5.0 / 8.3, rel=0.15)


def test_fmpy_simulate_ssp_drives_the_system_input(fmus, tmp_path):
    """The --system-input form: the system's input connector 'command' is connected to shaper.u,
    valid SSP, and fmpy's simulate_ssp drives it with input={'command': f}: the shaper's input is
    the command and the wiper reverses with it."""
    from fmpy.ssp.simulation import simulate_ssp

    path = ssp.export_scenario(tmp_path / "s.ssp", "shaped_zv", fmus["wiper"], fmus["shaper"], system_input=True)
    assert ssp.validate_ssp(path) == []
    text = ssd_of(path)
    assert '<ssd:Connector name="command" kind="input"' in text
    assert '<ssd:Connection startConnector="command" endElement="shaper" endConnector="u"' in text
    r = simulate_ssp(str(path), stop_time=1.6, step_size=1e-3, input={"command": _square})
    t = r["time"]
    assert list(r["shaper.u"][t < 0.999][-3:]) == [0.25] * 3 and list(r["shaper.u"][t > 1.001][:3]) == [-0.25] * 3
    assert r["wiper.drive.v"][t < 1.0][-1] > 0.2 and r["wiper.drive.v"][-1] < -0.1  # reversed with the command


def test_validator_reports_an_unconnected_input(fmus, tmp_path):
    path = ssp.export_scenario(tmp_path / "s.ssp", "baseline", fmus["wiper"], fmus["shaper"], system_input=True)
    bad = rewrite(path, tmp_path / "b.ssp", "SystemStructure.ssd",
                  lambda b: b.replace(b'<ssd:Connection startConnector="command"', b'<ssd:Connection startConnector="nowhere"'))
    problems = ssp.validate_ssp(bad)
    assert any("input shaper.u is not connected" in p for p in problems), problems
