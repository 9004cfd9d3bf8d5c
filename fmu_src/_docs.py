"""``documentation/index.html`` of the FMUs (used by ``build_fmu.py``; not bundled as code).

One page per FMU: what it models, its equations, every variable with unit and range, valid
communication steps, state and rollback, error behaviour, and what a host that is not a Python
process needs. The variable table is generated from the slave's variable list, so it cannot
drift from the modelDescription.
"""
from __future__ import annotations

import html
import platform
import sys

__all__ = ["render"]

_CSS = """
body { font-family: sans-serif; max-width: 60em; margin: 2em auto; line-height: 1.45; color: #222; }
h1, h2, h3 { color: #124; }
code, pre { background: #f3f3f3; padding: 0 .2em; }
pre { padding: .6em; overflow-x: auto; }
table { border-collapse: collapse; font-size: 90%; }
th, td { border: 1px solid #bbb; padding: .25em .5em; vertical-align: top; text-align: left; }
th { background: #e8edf3; }
.small { font-size: 85%; color: #555; }
"""


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _num(v) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _range(v) -> str:
    if v.type == "String":
        return "one of " + ", ".join(f"<code>{_e(c)}</code>" for c in v.choices) if v.choices else ""
    parts = []
    if v.min is not None:
        parts.append(f"{'&gt;' if v.min_open else '&ge;'} {v.min:g}")
    if v.max is not None:
        parts.append(f"{'&lt;' if v.max_open else '&le;'} {v.max:g}")
    if v.causality in ("output", "calculatedParameter"):
        return " and ".join(parts)
    return "finite" + (", " + " and ".join(parts) if parts else "")


def _variable_table(variables) -> str:
    rows = ["<tr><th>vr</th><th>name</th><th>causality</th><th>type</th><th>unit</th>"
            "<th>start</th><th>allowed</th><th>description</th></tr>"]
    for vr, v in enumerate(variables):
        start = "" if v.initial == "calculated" else _num(v.start)
        rows.append(
            f"<tr><td>{vr}</td><td><code>{_e(v.name)}</code></td><td>{_e(v.causality)}"
            f"<br><span class='small'>{_e(v.variability)}</span></td><td>{_e(v.type)}</td>"
            f"<td>{_e(v.unit)}</td><td>{_e(start)}</td><td>{_range(v)}</td>"
            f"<td>{_e(v.description)}</td></tr>")
    return "<table>\n" + "\n".join(rows) + "\n</table>"


def _host_section(package: str, native: bool) -> str:
    py = f"{sys.version_info.major}.{sys.version_info.minor}"
    try:
        import numpy

        np_version = numpy.__version__
    except ImportError:  # pragma: no cover
        np_version = "(not installed at build time)"
    try:
        import pythonfmu

        pf_version = pythonfmu.__version__
    except ImportError:  # pragma: no cover
        pf_version = "?"
    intro = f"""
<h2>What the host needs</h2>
<p>The slave is written with <a href="https://github.com/NTNU-IHB/PythonFMU">PythonFMU</a>
{_e(pf_version)}. The binaries embed no model code: they start (or join) a CPython interpreter
and run the Python slave under <code>resources/</code>. Built with CPython
{_e(platform.python_version())} and numpy {_e(np_version)}; the model code is plain Python 3
(CPython &ge; 3.10) plus numpy (&ge; 1.24), which the bundled core imports.</p>
<ul>
<li><b>Python hosts</b> (fmpy, libcosimpy, this project's master): nothing to do when numpy is
importable in the host's interpreter. The FMU runs <i>in the host's interpreter and shares its
<code>sys.modules</code></i>: it inserts its <code>resources</code> folder at the front of
<code>sys.path</code>. Its own code lives in the private package <code>{_e(package)}</code>, so a
host (or another FMU) that imports <code>wiper_model</code> or <code>shaper</code>, in any
version, does not change this FMU's results.</li>
"""
    if native:
        linux = f"""<li><b>Other hosts on Linux</b> (C/C++ tools): nothing to set. The linux64 library is
wiper-cosim's own FMI 2.0 layer: it finds the Python {py} it was built with from
<code>resources/native.cfg</code> (interpreter, libpython, home and package folders), loads
libpython itself and starts it isolated from the host's <code>PYTHONHOME</code> and
<code>PYTHONPATH</code>. To use another installation of Python {py} (with numpy), set
<code>WIPERCOSIM_PYTHON</code> to a file of <code>python.*</code> lines, written by
<code>python build_fmu.py --python-config FILE</code> under that Python. When no suitable Python
is found, <code>fmi2Instantiate</code> returns NULL and logs what it looked for and where. The
host may end as it likes (return from <code>main</code>, <code>exit()</code>, <code>_exit()</code>)
and call from any thread.</li>
"""
    else:
        linux = f"""<li><b>Other hosts on Linux</b> (C/C++ tools): this build carries PythonFMU's linux64
binary (no C compiler was found at build time). It does not link libpython: load
<code>libpython{py}.so.1.0</code> with global symbols before the FMU (<code>dlopen(path,
RTLD_NOW | RTLD_GLOBAL)</code>, or <code>LD_PRELOAD</code>), set <code>PYTHONHOME</code> to that
installation's prefix and <code>PYTHONPATH</code> to the <code>site-packages</code> that hold
numpy. That library writes into memory it has freed when the process calls <code>exit()</code>
unless the interpreter is finalised first (this FMU does that from the interpreter's
<code>atexit</code> handlers, which run in Python hosts); a C host should finalise the
interpreter or end with <code>_exit()</code>.</li>
"""
    windows = """<li><b>Other hosts on Windows</b>: the win64 DLL is PythonFMU's; it imports
<code>python3.dll</code>: put the folder of a 64-bit CPython 3 (with numpy installed) on
<code>PATH</code>, and set <code>PYTHONHOME</code>/<code>PYTHONPATH</code> if needed.</li>
<li><code>needsExecutionTool="true"</code> says so in the modelDescription: the FMU is not
self-contained C code.</li>
</ul>
"""
    return intro + linux + windows


def _step_bound(cls) -> str:
    name = getattr(cls, "INTERNAL_STEP", None)
    n = getattr(cls, "MAX_INTERNAL_STEPS", None)
    internal = (f"longer than {n:g} internal steps (<code>h &gt; {n:g} &times; {_e(name)}</code>)"
                if name and n else "")
    return f"""<li><b>Longest step.</b> <code>fmi2DoStep</code> refuses at once (before any work)
a step {internal}{" or " if internal else ""}one that ends after <code>stopTime</code> (beyond a
relative 1e-9) when the host defined it in <code>fmi2SetupExperiment</code>; the message states
the bound. Split long steps (<code>fmi2CancelStep</code> is not supported).</li>
"""


def _error_section(cls=None, native: bool = True) -> str:
    if not native:
        return _ERRORS_PYTHONFMU.replace("{{step_bound}}", _step_bound(cls) if cls is not None else "")
    return _ERRORS_NATIVE.replace("{{step_bound}}", _step_bound(cls) if cls is not None else "")


_ERRORS_NATIVE = """
<h2>Bad input, errors and status codes</h2>
<p>Every refusal is logged naming the variable, the value reference or the reason.
Messages of status <code>fmi2Warning</code>, <code>fmi2Error</code> and <code>fmi2Fatal</code>
reach the host's logger whether logging is on or off; <code>fmi2OK</code> and
<code>fmi2Discard</code> messages only while it is on (FMI 2.0 section 2.1.3).</p>
<ul>{{step_bound}}
<li>Parameters are validated when initialization ends: <code>fmi2ExitInitializationMode</code>
returns <code>fmi2Error</code> and logs each bad value (the variable, the value and the allowed
range). The FMU then <b>refuses to step</b>: every <code>fmi2DoStep</code> returns
<code>fmi2Discard</code> and logs why.</li>
<li>Inputs are validated at every <code>fmi2DoStep</code>: a non-finite or out-of-range input, a
step size that is not a finite number &gt; 0, or a <code>currentCommunicationPoint</code> other
than the FMU's time, gives <code>fmi2Discard</code> with a logged error, and the FMU state is
left unchanged: the host may correct the input and call <code>fmi2DoStep</code> again.</li>
<li>Setting an output, a calculated parameter or a parameter after initialization, or a value
reference that does not exist or has another type (get or set), returns <code>fmi2Error</code>
(the value is ignored; an unknown Real reads as NaN, an Integer as 0) and the FMU refuses to step
from then on.</li>
<li><code>fmi2Instantiate</code> returns NULL, with the reason logged, for
<code>fmi2ModelExchange</code>, another FMU's GUID, a resource location that is not an existing
folder, an incomplete <code>resources</code> folder and no suitable Python.</li>
<li>While the parameters are invalid (the FMU was not initialized) every output and calculated
parameter reads as 0.</li>
<li><code>fmi2SetFMUstate</code> with a state that is not a valid state of this build of this FMU
(a serialised state carries a format version, its length and a SHA-256 checksum, checked by
<code>fmi2DeSerializeFMUstate</code>) returns <code>fmi2Error</code> with the reason and leaves
the FMU refusing to step until a valid state is set or it is reset.</li>
<li>No Python exception escapes the slave: other instances (of this or any FMU) are unaffected,
and <code>fmi2Reset</code> brings the instance back to its just-instantiated state. Should one
escape, the call returns <code>fmi2Fatal</code> with the exception logged, and every later call
but <code>fmi2FreeInstance</code> returns <code>fmi2Error</code>.</li>
<li>After <code>fmi2Discard</code> the state at the last successful communication point is
intact: <code>fmi2SetFMUstate</code> with a state saved earlier brings the FMU back, errors
included (a state saved before a sticky error has none).</li>
</ul>
"""

_ERRORS_PYTHONFMU = """
<h2>Bad input, errors and status codes</h2>
<p>This build carries PythonFMU's linux64 binary. <b>Turn logging on</b> (<code>loggingOn =
fmi2True</code> in <code>fmi2Instantiate</code>, or <code>fmi2SetDebugLogging</code>):
PythonFMU forwards the FMU's messages to the host only then. With logging off, PythonFMU 0.7
drops every message; this FMU then sends its error messages (status <code>fmi2Error</code>, up
to 10 distinct ones per instance) to the host's logger callback itself when it recognises
PythonFMU 0.7.0's Linux library.</p>
<ul>{{step_bound}}
<li>Parameters are validated when initialization ends (<code>fmi2ExitInitializationMode</code>,
which returns <code>fmi2OK</code> because PythonFMU ignores the slave's answer there): each bad
value is logged with status <code>fmi2Error</code>. The FMU then <b>refuses to step</b>: every
<code>fmi2DoStep</code> returns <code>fmi2Discard</code> and logs why.</li>
<li>Inputs are validated at every <code>fmi2DoStep</code>: a bad input, step size or
communication point gives <code>fmi2Discard</code> with a logged error, the state unchanged.</li>
<li>Setting what may not be set, or an unknown value reference, is logged as an error and the FMU
refuses to step from then on; PythonFMU 0.7 makes the get/set call itself return
<code>fmi2OK</code> (its only other answer is <code>fmi2Fatal</code>). So does a refused
<code>fmi2SetFMUstate</code>.</li>
<li>While the parameters are invalid every output and calculated parameter reads as 0.</li>
<li>No Python exception escapes the slave: the FMU never returns <code>fmi2Fatal</code> because
of a bad value.</li>
</ul>
"""


def _state_section() -> str:
    return """
<h2>State, rollback, reset, instances</h2>
<ul>
<li><code>canGetAndSetFMUstate</code> and <code>canSerializeFMUstate</code> are true. The FMU state
is the whole internal state (the core's state including the discrete parts, the time, the
inputs, the error flag), deep-copied when saved and when restored, so one saved state can be
restored any number of times: save, step, restore, step again gives identical outputs. A
serialised state is plain data (pickle protocol 4, loaded without any class lookup).</li>
<li><code>fmi2Reset</code> creates a fresh slave: parameters back to their start values.</li>
<li>Instances share nothing (no module-level state); any number can run in one process
(<code>canBeInstantiatedOnlyOncePerProcess</code> is false).</li>
</ul>
"""


_WIPER = """
<h2>What it models</h2>
<p>A windscreen wiper's arm and blade in the plane of the wiping direction <i>x</i> and the glass
normal <i>y</i>: the 2D spring-mass model of Okura et al. (SAE 2000) and Goto et al. (2001) as
adopted by Salim et al. (vibration and noise of the wiper with input shaping), in condition AC
(rubber shoulder free, lip on the glass), extended to a whole wiping cycle (contact physics v2):
the lip tip <b>sticks</b>, <b>slips</b> (with its own small mass, so slip ends on the contact
point's velocity), <b>lifts off</b> (flight: the blade jump, N = 0) or <b>flips</b> through
upright at a reversal (the lip leans at &plusmn;<code>contact.angle</code> on its stops). The arm
base is driven along <i>x</i> by the velocity command <code>drive.v_cmd</code> through the drive
(<code>drive.model</code>: ideal, ramp, scurve, servo or linkage). Outputs: blade motion (the
paper's noise signal is the acceleration, its vibration signal the displacement), contact forces,
the contact mode, the lip's slip velocity and attitude, and the energy accounts
(<code>energy.stored(t) - energy.stored(0) = energy.input - energy.dissipated</code>).
Parameters carry their provenance (paper, calibrated, chosen, tuned) in their descriptions. The
defaults are the calibration's fit to the paper's Table 2: the ramp drive with
<code>drive.t_rev</code> = 0.267 s, the lip fixed on its stop, and fitted friction and damping;
<code>blade.lip_model = 'flip'</code> turns the lip's flip on (where the contact angle acts through
the lip's geometry).</p>

<h2>Equations</h2>
<p>State: arm tip <i>x<sub>A</sub></i>, <i>y<sub>A</sub></i> (<code>blade.x</code>,
<code>blade.y</code>), their velocities, the lip tip <i>x<sub>E</sub></i>, <i>v<sub>E</sub></i>
(<code>contact.x_E</code>, <code>contact.v_slip</code>), the arm base <i>x<sub>B</sub></i>
(<code>drive.x</code>, <code>drive.v</code>), the mode (0 stick, 1 slip, 2 flight, 3 flip), the
slip direction <i>s</i> = sign(v_E) and the stop side <i>sg</i>.</p>
<pre>
e   = x_A + (y_A - theta_G x_A) tan(theta_H) - x_B,   F_a = k_x e + c_x de/dt,   u = y_A - theta_G x_A
d   = -u  [+ l (cos(phi) - cos(theta_F)) in FLIP, sin(phi) = (x_A - x_E)/l]   (normal penetration)
N   = max(0, k_n d + c_n d') for d &gt; 0 in contact, 0 in FLIGHT
P   = k_t (x_A - l sin(sg theta_F) - x_E) + c_t (x_A' - v_E)   STICK, SLIP, FLIGHT
P   = -N tan(phi)                                               FLIP (the lip is a strut)
m_x x_A'' = -F_a - F_x0 - P + theta_G (tan(theta_H) F_a + k_y u - N)
m_y y_A'' = -F_a tan(theta_H) - k_y u - c_y y_A' - F_y0 + N
m_lip v_E' = P - s mu(|v_E|) N  (SLIP),  P  (FLIGHT);   v_E = 0 (STICK, FLIP)
mu(v) = mu_k + (mu_0 - mu_k) exp(-(v/v_s)^2),  mu_0 = stribeck_ratio mu_k &lt;= mu_s
F_x0 = -sin(theta_F)/cos(theta_H + theta_F) F0,   F_y0 = cos(theta_F)/cos(theta_H + theta_F) F0
k_t = k_c / (1 + kappa), l = l_a/2 + l_b + l_c, c_t = 2 zeta_lip sqrt(k_t m_lip)
</pre>
<p>Switching: STICK &rarr; SLIP when |P| &ge; mu_s N; STICK &rarr; FLIP when sg P + N tan(theta_F)
&le; 0 (the arm pushes the lip off its stop); SLIP &rarr; STICK when v_E reaches 0 and |P| &le;
mu_s N; FLIP &rarr; STICK on reaching a stop; &rarr; FLIGHT when min(k_n d + c_n d', k_n d) falls
below N_lo (<code>contact.N_lo</code>); FLIGHT &rarr; contact when it rises above N_hi
(<code>contact.N_hi</code>). Switches are located inside the substep (regula falsi, 1e-10 s),
never smoothed. <code>blade.lip_model = 'fixed'</code> removes the flip (the lip stays on its stop).
With <code>'flip'</code> and tan(theta_F) &ge; mu_s the tip slips before the lip can leave its stop, so it
never flips: initialization logs that as a warning (status warning, category logStatusWarning).
<i>k_x</i>, <i>k_n</i> (<code>arm.k_x</code>, <code>contact.k_n</code>) are solved so that the
stick-mode eigenfrequencies are <code>arm.f_stick_x</code> and <code>arm.f_stick_y</code> (paper:
92.72 and 128.2 Hz). Drive: <code>'ideal'</code> gives x_B' = v_cmd; <code>'servo'</code> gives
x_B''' = w^2 (v_cmd - x_B') - 2 zeta w x_B'' with w = 2 pi <code>drive.f_hz</code>, zeta =
<code>drive.zeta</code>; <code>'ramp'</code> and <code>'scurve'</code> spread each command change
over <code>drive.t_rev</code> (constant acceleration, or jerk-limited); <code>'linkage'</code> is a
motor crank through a four-bar whose crank speed follows |v_cmd|. The model starts at its static
equilibrium (base at rest at 0, lip stuck and unloaded on its +1 stop) at <code>startTime</code>.</p>

<h2>Communication steps</h2>
<ul>
<li>Any step size &gt; 0 is accepted (<code>canHandleVariableCommunicationStepSize</code>): the
step is split into equal substeps of at most <code>solver.max_substep</code> (and at most 0.25 over
the fastest rate of the current parameters, so no parameter in its range diverges) of a second-order
explicit scheme (velocity Verlet, one force evaluation per substep). Results do not depend on
the communication step beyond rounding as long as the substeps are the same: a 1e-3 s step
matches ten 1e-4 s steps to the core's tolerance (measured: identical to the last bit when
both split into the same substeps). The core's accuracy is set by
<code>solver.max_substep</code> (default {{max_substep}} s; see its description). The first step
in each contact mode after instantiation takes 10-20 ms longer: the core builds that mode's
substep loop then, once per instance.</li>
<li><code>drive.v_cmd</code> is held constant over each step (zero-order hold; no input
interpolation). Outputs are the values at the end of the step; none depends on the input at the
same instant (no direct feedthrough): set the command, then step.</li>
<li>Recommended: 1e-3 s communication steps (the FMI boundary costs a few microseconds per call,
the core about a microsecond per substep); the command reversal of the paper is smooth on that
scale with the servo drive.</li>
<li><code>blade.ax_peak</code>, <code>blade.ay_peak</code> hold the peak absolute accelerations
over every internal substep, so peaks between communication points are not lost;
<code>contact.n_slip</code>, <code>contact.n_jump</code> count transitions.</li>
</ul>
"""

_SHAPER = """
<h2>What it models</h2>
<p>An input shaper: the command <i>u</i> is convolved with a train of impulses designed so that
a vibration mode of natural frequency <code>shaper.f_hz</code> and damping
<code>shaper.zeta</code> is left without residual vibration (Singer and Seering); optionally a
second mode (<code>shaper.f2_hz</code> &gt; 0, same family, the two shapers convolved). The
families are those of the shaper core's registry: ZV, ZVD, ZVDD, ZVDDD (zero vibration and
derivatives), MZV, and the extra-insensitive EI, 2-hump EI, 3-hump EI (tolerated vibration
<code>shaper.vtol</code>); <code>none</code> passes the command through. In this project it
shapes the wiper's drive velocity command (<code>WiperDynamics.drive.v_cmd</code>).</p>

<h2>Equations</h2>
<pre>
y(t) = sum_i A_i u(t - t_i),    t_1 = 0,  sum_i A_i = 1          (designed shaper)
ZV:  A = [1, K]/(1 + K) at t = [0, T_d/2],  K = exp(-zeta pi / sqrt(1 - zeta^2)),
     T_d = 1 / (f sqrt(1 - zeta^2))
residual vibration V = exp(-zeta w t_N) sqrt(C^2 + S^2),
     C = sum_i A_i exp(zeta w t_i) cos(w_d t_i),  S = sum_i A_i exp(zeta w t_i) sin(w_d t_i)
</pre>
<p>The filter is discrete: with sample time Ts = <code>shaper.sample_time</code>,
y[k] = sum_j c_j u[k - n_j], taps c_j on the sample grid. Impulses between two samples are
spread over neighbouring samples so that the realised filter keeps the design's exact response
at every design mode. By default (<code>shaper.realisation = 'positive'</code>) every tap is
non-negative: the shaped command stays within the command's range and is monotone through a
reversal. <code>'matched'</code> also keeps each impulse's mean delay, with small negative taps
(a shaped step overshoots); <code>'linear'</code> and <code>'nearest'</code> are the plain
interpolation and rounding. It needs at least four samples per damped period (f_d Ts &le; 1/4). The taps sum to one: a
constant command passes unchanged. <code>shaper.duration</code> is the shaper's length (the
delay added to the end of a move), <code>shaper.n_impulses</code> and
<code>shaper.n_taps</code> its size.</p>

<h2>Communication steps</h2>
<ul>
<li>The filter samples at t_n = startTime + n Ts. <code>fmi2DoStep(t, h)</code> runs every
sample in [t, t + h) with <code>u</code> held at the value set for the step; any h &gt; 0 is
accepted. After the step <code>y</code> is the output at the last of those samples (unchanged if
the step held none) and <code>y_mean</code> their mean.</li>
<li>Exact (identical to the core's <code>StreamingShaper.step</code> on the same samples) when
the communication step is a whole multiple of Ts; use h = Ts to feed every filter sample to the
consumer. With h = m Ts, <code>u</code> is sampled once per communication step, and
<code>y_mean</code> is the shaped command's average over the step.</li>
<li><code>y</code> does not depend on <code>u</code> at the same instant (no direct feedthrough):
set <code>u</code> for the step, call <code>fmi2DoStep</code>, then read <code>y</code> as the
shaped command for that same step (this is the project's master's order). Before the first
step <code>y</code> = <code>shaper.u_start</code>.</li>
</ul>
"""


def render(model: str, cls, variables, *, guid: str, package: str, digest: str, units: dict,
           native: bool = True) -> str:
    """The HTML page of FMU ``model``."""
    body = {"WiperDynamics": _WIPER, "InputShaper": _SHAPER}[model]
    for v in variables:
        if v.name == "solver.max_substep":
            body = body.replace("{{max_substep}}", f"{v.start:g}")
    used_units = sorted({v.unit for v in variables if v.unit})
    unit_rows = "".join(f"<tr><td><code>{_e(u)}</code></td><td>{_e(_unit_text(u, units))}</td></tr>"
                        for u in used_units)
    default = ", ".join(f"{k} = {v:g}" for k, v in cls.DEFAULT_EXPERIMENT.items())
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{_e(model)} FMU</title><style>{_CSS}</style></head>
<body>
<h1>{_e(model)}</h1>
<p>{_e(cls.description)}</p>
<p class="small">FMI 2.0 co-simulation, made by wiper-cosim <code>build_fmu.py</code> with
PythonFMU{" and wiper-cosim's own FMI layer" if native else ""}. GUID <code>{_e(guid)}</code>; sources digest <code>{_e(digest[:16])}</code>; private
package <code>{_e(package)}</code>. Default experiment: {_e(default)}.</p>
{body}
<h2>Variables</h2>
<p>Value references are stable for a given build (same sources, same references). FMI
<code>min</code>/<code>max</code> are inclusive; where a bound itself is not allowed the table
says &gt; or &lt;, the FMU rejects it, and the modelDescription declares the nearest double
inside the range instead (<code>&gt; 0</code> is declared <code>min="5e-324"</code>), so every
declared value passes the range check.</p>
{_variable_table(variables)}
<h3>Units</h3>
<table><tr><th>unit</th><th>in SI base units</th></tr>{unit_rows}</table>
{_state_section()}
{_error_section(cls, native)}
{_host_section(package, native)}
</body>
</html>
"""


def _unit_text(name: str, units: dict) -> str:
    if name not in units:
        return ""
    exps, factor = units[name]
    text = " ".join(f"{k}^{v}" if v != 1 else k for k, v in exps.items()) or "dimensionless"
    return text if factor == 1.0 else f"{factor:.15g} {text}"
