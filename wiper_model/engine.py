"""Many runs at once: a compiled port of :class:`~wiper_model.stepper.WiperStepper` (numba).

:func:`run_many` takes many parameter sets and their commands and returns per-run metrics
(substep peaks, event counts, final state, energy accounts), with optional recording of chosen
signals at the communication step.  The compiled kernel (:mod:`wiper_model._engine_kernel`) is
a line-by-line port of the stepper: each run gives the stepper's numbers bit for bit (peaks,
counts, final state and recorded signals ``==``, tested over 200+ seeded parameter sets).  The
pure-Python stepper stays the reference and what the FMU bundles.

- numba is optional (``pip install -e '.[fast]'``).  Without it every run goes through the
  stepper, and one line says so (logger ``wiper_model.engine``, level WARNING).
- Compiled kernels are cached in ``$NUMBA_CACHE_DIR`` if set, else ``$WIPER_COSIM_CACHE_DIR``,
  else ``$XDG_CACHE_HOME/wiper-cosim/numba`` (``~/.cache/wiper-cosim/numba``).  A cache folder
  that cannot be written is not an error: the kernels are then compiled in each process (one
  line says so).
- The command is built per step, as :class:`scenarios.runner.InProcess` builds it: at step
  ``k`` the square command ``u_k = square_command(k dt, v0, stroke_s)`` goes through the
  shaper's grid taps (``StreamingShaper.process``: ``y_k = u_k + sum_j c_j (u_{k - n_j} - u_k)``
  over the taps with ``n_j >= 1``, ``u`` = 0 before the start) and the wiper advances over
  ``[k dt, (k+1) dt)`` with ``y_k`` held.  No command matrix is held in memory.
- Compiled drives: ``ideal``, ``servo``, ``ramp``, ``scurve`` and ``linkage``.  A ramp or
  S-curve run with more than 256 command changes in progress at once (a long ``t_rev`` with a
  long shaper) is re-run on the stepper, and one line says so.

This module imports numpy; numba only when a kernel is first needed.  ``import wiper_model``
loads neither.
"""
from __future__ import annotations

import logging
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .drive import check_command, square_command
from .model import coeffs
from . import stepper as _stepper
from .stepper import OUTPUT_SPECS, WiperStepper

__all__ = ["Command", "ManyResult", "run_many", "available", "warm_up", "cache_dir", "SIGNALS",
           "ENGINES", "EngineError"]

log = logging.getLogger(__name__)

#: Signals :func:`run_many` can record: every stepper output, then the unshaped and the applied command.
SIGNALS: tuple = tuple(s.name for s in OUTPUT_SPECS) + ("command.u", "drive.v_cmd")
_SIGNAL_CODE = {name: i for i, name in enumerate(SIGNALS)}
#: ``engine=`` choices: compiled when numba is installed (``auto``), always compiled, always the stepper.
ENGINES = ("auto", "numba", "stepper")
_DRIVE_KIND = {"ideal": 0, "servo": 1, "ramp": 2, "scurve": 3, "linkage": 4}
_STATUS_TEXT = {0: "the run reached t_end"}


class EngineError(ValueError):
    """A many-run request is invalid (names the argument, its value and what is allowed)."""


# -- commands ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Command:
    """The square drive command of one run and its shaper, as grid taps.

    ``taps``: ``((n_1, c_1), (n_2, c_2), ...)``, the delays (whole communication steps, >= 1)
    and coefficients of the shaper's discrete realisation after its first tap, in increasing
    delay: what ``shaper.StreamingShaper(s, dt)`` holds (see :meth:`from_filter`).  Empty: unshaped.
    """

    v0: float = 0.25
    stroke_s: float = 1.0
    taps: tuple = ()

    def __post_init__(self):
        check_command(self.v0, self.stroke_s)
        taps = tuple((int(n), float(c)) for n, c in self.taps)
        last = 0
        for n, c in taps:
            if not (n > last and math.isfinite(c)):
                raise EngineError(f"taps = {self.taps!r} is not allowed: must be (delay, coefficient) pairs "
                                  "with increasing whole delays >= 1 and finite coefficients")
            last = n
        object.__setattr__(self, "taps", taps)

    @classmethod
    def from_filter(cls, flt, v0: float = 0.25, stroke_s: float = 1.0) -> "Command":
        """The command shaped by a realised filter (``shaper.StreamingShaper``, or anything with
        ``offsets`` and ``coefficients`` on the step grid); None: unshaped."""
        if flt is None:
            return cls(v0, stroke_s)
        return cls(v0, stroke_s, tuple((n, c) for n, c in zip(flt.offsets, flt.coefficients) if n > 0))

    def value(self, k: int, dt: float) -> tuple:
        """``(u_k, y_k)``: the unshaped and the shaped command on step ``k`` (pure Python, the
        arithmetic of ``StreamingShaper.process``)."""
        u = square_command(k * dt, self.v0, self.stroke_s)
        if not self.taps:
            return u, u
        acc = 0.0
        for n, c in self.taps:
            j = k - n
            acc += c * ((square_command(j * dt, self.v0, self.stroke_s) if j >= 0 else 0.0) - u)
        return u, u + acc


# -- results -----------------------------------------------------------------------------------
@dataclass
class ManyResult:
    """Per-run results of :func:`run_many` (arrays of length ``n``, in the order of the runs).

    ``status`` 0: the run reached ``t_end``; -1: it failed (``message[i]`` says why; its other
    entries are then not meaningful).  ``engine[i]``: ``"numba"`` or ``"stepper"``.
    ``state``: the 12 continuous states ``(x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE)`` at the
    end; ``energy``: ``(stored, input, dissipated, released)`` in J; ``powers``: the input and
    dissipated power the energy accounts carry on (the last item of the stepper's state).  ``signals[name]``: the
    recorded signal, shape ``(n, len(time))``, at ``time`` (row 0: the initial outputs).
    """

    n: int
    t_end: float
    dt: float
    status: np.ndarray
    message: list
    engine: list
    ax_peak: np.ndarray
    ay_peak: np.ndarray
    n_slip: np.ndarray
    n_jump: np.ndarray
    t_first_jump: np.ndarray
    t: np.ndarray
    state: np.ndarray
    mode: np.ndarray
    s: np.ndarray
    sg: np.ndarray
    N: np.ndarray
    P: np.ndarray
    Nc: np.ndarray
    energy: np.ndarray
    e0: np.ndarray
    drive_state: list
    powers: np.ndarray
    time: np.ndarray
    signals: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> np.ndarray:
        return self.status == 0

    def get_state(self, i: int) -> tuple:
        """Run ``i``'s final state as :meth:`WiperStepper.get_state` returns it."""
        return (float(self.t[i]), tuple(float(v) for v in self.state[i]), int(self.mode[i]), float(self.s[i]),
                float(self.sg[i]), float(self.N[i]), float(self.P[i]), float(self.Nc[i]), int(self.n_slip[i]),
                int(self.n_jump[i]), float(self.t_first_jump[i]), float(self.ax_peak[i]), float(self.ay_peak[i]),
                float(self.energy[i, 1]), float(self.energy[i, 2]), float(self.energy[i, 3]), float(self.e0[i]),
                self.drive_state[i], (float(self.powers[i, 0]), float(self.powers[i, 1])))

    def metrics(self, i: int) -> dict:
        """Run ``i``'s headline numbers, keyed by the stepper's output names."""
        return {"status": int(self.status[i]), "message": self.message[i], "engine": self.engine[i],
                "blade.ax_peak": float(self.ax_peak[i]), "blade.ay_peak": float(self.ay_peak[i]),
                "contact.n_slip": int(self.n_slip[i]), "contact.n_jump": int(self.n_jump[i]),
                "t_first_jump": float(self.t_first_jump[i]), "energy.stored": float(self.energy[i, 0]),
                "energy.input": float(self.energy[i, 1]), "energy.dissipated": float(self.energy[i, 2])}


def _empty_result(n, t_end, dt, n_rows, names):
    nan = np.full(n, np.nan)
    return ManyResult(
        n=n, t_end=t_end, dt=dt, status=np.zeros(n, dtype=np.int64), message=[_STATUS_TEXT[0]] * n,
        engine=[""] * n, ax_peak=nan.copy(), ay_peak=nan.copy(), n_slip=np.zeros(n, dtype=np.int64),
        n_jump=np.zeros(n, dtype=np.int64), t_first_jump=nan.copy(), t=nan.copy(), state=np.full((n, 12), np.nan),
        mode=np.zeros(n, dtype=np.int64), s=nan.copy(), sg=nan.copy(), N=nan.copy(), P=nan.copy(), Nc=nan.copy(),
        energy=np.full((n, 4), np.nan), e0=nan.copy(), drive_state=[None] * n, powers=np.full((n, 2), np.nan),
        time=np.arange(n_rows) * 0.0,
        signals={k: np.full((n, n_rows), np.nan) for k in names})


# -- the compiled kernel -------------------------------------------------------------------------
_KERNEL = {}


def cache_dir() -> str:
    """The folder compiled kernels are cached in (see the module doc)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    if os.environ.get("WIPER_COSIM_CACHE_DIR"):
        return os.environ["WIPER_COSIM_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "wiper-cosim", "numba")


def _say_once(key: str, message: str) -> None:
    if key not in _KERNEL.setdefault("said", set()):
        _KERNEL["said"].add(key)
        log.warning(message)


def _kernel():
    """The kernel module, imported on first use (None without numba)."""
    if "module" in _KERNEL:
        return _KERNEL["module"]
    try:
        import numba
    except ImportError:
        _say_once("no-numba", "wiper_model.engine: numba is not installed (pip install -e '.[fast]'): "
                              "the runs go through the pure-Python stepper")
        _KERNEL["module"] = None
        return None
    cfg = numba.core.config
    saved = cfg.CACHE_DIR
    cfg.CACHE_DIR = cache_dir()
    try:
        from . import _engine_kernel as k
    finally:
        cfg.CACHE_DIR = saved   # the kernels' cache locators keep their folder
    if not k.CACHE:
        _say_once("no-cache", f"wiper_model.engine: the cache folder {cache_dir()} cannot be written: "
                              "the kernels are compiled in each process")
    _KERNEL["module"] = k
    return k


def available() -> bool:
    """True when the compiled engine can run (numba is installed)."""
    return _kernel() is not None


def warm_up() -> float:
    """Compile (or load from the cache) the kernel; returns the seconds it took (0 without numba)."""
    if _kernel() is None:
        return 0.0
    t0 = time.perf_counter()
    from .params import WiperParameters

    run_many([WiperParameters()], Command(), t_end=1e-3, dt=1e-3, engine="numba", threads=1)
    return time.perf_counter() - t0


# -- inputs --------------------------------------------------------------------------------------
def _span(t_end, dt) -> int:
    for name, v in (("t_end", t_end), ("dt", dt)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise EngineError(f"{name} = {v!r} is not allowed: must be a finite number > 0 s")
    n = int(round(t_end / dt))
    if n < 1:
        raise EngineError(f"t_end = {t_end!r} is not allowed: must be at least one step dt = {dt!r} s")
    return n


def _commands(commands, n) -> list:
    if isinstance(commands, Command):
        return [commands] * n
    commands = list(commands)
    if len(commands) != n or not all(isinstance(c, Command) for c in commands):
        raise EngineError(f"commands: {len(commands)} given for {n} parameter sets: must be one Command "
                          "or one per parameter set")
    return commands


def _record_names(record) -> tuple:
    names = tuple(record)
    for nm in names:
        if nm not in _SIGNAL_CODE:
            raise EngineError(f"record = {nm!r} is not allowed: must be one of {', '.join(SIGNALS)}")
    return names


def _failure_message(status, t, h) -> str:
    if status == 1:
        return (f"more than {_stepper.MAX_EVENTS_PER_SUBSTEP} contact switches inside one substep of {h!r} s at "
                f"t = {t!r} s: an accumulation of switches the model does not resolve; the step was not taken")
    return f"the run failed at t = {t!r} s"


# -- the stepper path ----------------------------------------------------------------------------
def _run_stepper(res, i, p, cmd, n_steps, dt, names, every):
    """Run ``i`` on :class:`WiperStepper` (the reference), the runner's loop."""
    res.engine[i] = "stepper"
    try:
        st = WiperStepper(p)
        rec = [res.signals[nm][i] for nm in names]
        if names:
            out = st.outputs()
            for arr, nm in zip(rec, names):
                arr[0] = 0.0 if nm in ("command.u", "drive.v_cmd") else out[nm]
        step = st.step
        for k in range(n_steps):
            u, y = cmd.value(k, dt)
            step(k * dt, dt, y)
            if names and (k + 1) % every == 0:
                out = st.outputs()
                out["command.u"], out["drive.v_cmd"] = u, y
                row = (k + 1) // every
                for arr, nm in zip(rec, names):
                    arr[row] = out[nm]
    except ValueError as exc:  # StepError, DriveError
        res.status[i] = -1
        res.message[i] = str(exc)
        return
    (t, stt, mode, s, sg, N, P, Nc, n_slip, n_jump, tfj, axp, ayp, e_in, e_diss, e_rel, e0, drv, pw) = st.get_state()
    res.t[i], res.state[i], res.mode[i], res.s[i], res.sg[i] = t, stt, mode, s, sg
    res.N[i], res.P[i], res.Nc[i], res.n_slip[i], res.n_jump[i] = N, P, Nc, n_slip, n_jump
    res.t_first_jump[i], res.ax_peak[i], res.ay_peak[i], res.e0[i] = tfj, axp, ayp, e0
    res.energy[i] = (st.energy()[0], e_in, e_diss, e_rel)
    res.drive_state[i] = drv
    res.powers[i] = pw


# -- the compiled path ---------------------------------------------------------------------------
def _pack(k, params, cmds, dt):
    """The kernel's input arrays for ``params`` / ``cmds`` at communication step ``dt``: each run
    starts from its stepper's reset state, with its substeps as ``WiperStepper.step`` splits ``dt``."""
    n = len(params)
    coef = np.zeros((n, k.N_COEF))
    kind = np.zeros(n, dtype=np.int64)
    dp = np.zeros((n, k.N_DP))
    ds = np.zeros((n, k.N_DS))
    h = np.zeros(n)
    nsub = np.zeros(n, dtype=np.int64)
    st0 = np.zeros((n, 12))
    sf0 = np.zeros((n, 8))
    mode0 = np.zeros(n, dtype=np.int64)
    v0 = np.array([c.v0 for c in cmds], dtype=float)
    stroke = np.array([c.stroke_s for c in cmds], dtype=float)
    tap_start = np.zeros(n + 1, dtype=np.int64)
    tap_start[1:] = np.cumsum([len(c.taps) for c in cmds])
    tap_n = np.array([t[0] for c in cmds for t in c.taps], dtype=np.int64)
    tap_c = np.array([t[1] for c in cmds for t in c.taps], dtype=float)
    for r, p in enumerate(params):
        c = coeffs(p)
        coef[r, : len(c)] = [float(v) for v in c]
        coef[r, k.K_A] = p.k_a
        coef[r, k.K_C] = p.k_c
        kind[r] = _DRIVE_KIND[p.drive_model]
        stp = WiperStepper(p)
        (_, stt, mode, s, sg, N, P, Nc, _, _, _, axp, ayp, _, _, _, e0, drv, _) = stp.get_state()
        st0[r] = stt
        sf0[r] = (s, sg, N, P, Nc, axp, ayp, e0)
        mode0[r] = mode
        dp[r, k.DP_T_REV] = p.t_rev_s
        if drv is not None:
            ds[r, : len(drv)] = drv
        if p.drive_model == "linkage":
            lk = stp._drive
            dp[r, k.DP_A: k.DP_K + 1] = lk._consts
            dp[r, k.DP_WPV] = lk._w_per_v
        nsub[r] = max(1, math.ceil(dt / p.substep_s - 1e-9))   # WiperStepper.step splits dt so
        h[r] = dt / int(nsub[r])
    return coef, kind, dp, ds, h, nsub, v0, stroke, tap_start, tap_n, tap_c, st0, sf0, mode0


def _threads(threads, n) -> int:
    if threads is None:
        try:
            threads = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            threads = os.cpu_count() or 1
    return max(1, min(int(threads), n))


def _run_kernel(k, res, idx, params, cmds, n_steps, dt, names, every, threads):
    coef, kind, dp, ds, h, nsub, v0, stroke, tap_start, tap_n, tap_c, st0, sf0, mode0 = _pack(k, params, cmds, dt)
    codes = np.array([_SIGNAL_CODE[nm] for nm in names], dtype=np.int64)
    n_rows = n_steps // every + 1
    rec = np.zeros((len(params), n_rows if names else 1, len(names)))
    rf = np.zeros((len(params), k.N_RF))
    ri = np.zeros((len(params), k.N_RI), dtype=np.int64)
    n = len(params)
    n_threads = _threads(threads, n)
    extra = (int(_stepper.MAX_EVENTS_PER_SUBSTEP), float(_stepper.EVENT_TOL_S))

    def batch(ab):
        a, b = ab
        k.run_batch(coef[a:b], kind[a:b], dp[a:b], ds[a:b], h[a:b], nsub[a:b], n_steps, float(dt), v0[a:b],
                    stroke[a:b], tap_start[a:b + 1], tap_n, tap_c, st0[a:b], sf0[a:b], mode0[a:b], codes,
                    int(every), rec[a:b], rf[a:b], ri[a:b], *extra)

    if n_threads == 1:
        batch((0, n))
    else:
        # the kernel releases the GIL: threads take small batches as they free up (runs differ in cost)
        size = max(1, min(16, n // (4 * n_threads)))
        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(batch, [(a, min(a + size, n)) for a in range(0, n, size)]))
    retry = []
    for r, i in enumerate(idx):
        status = int(ri[r, k.I_STATUS])
        if status == k.ST_CAPACITY:
            retry.append((i, params[r], cmds[r]))
            continue
        res.engine[i] = "numba"
        if status != k.ST_OK:
            res.status[i] = -1
            res.message[i] = _failure_message(status, float(rf[r, k.R_ERR_T]), float(rf[r, k.R_ERR_H]))
            continue
        f = rf[r]
        res.ax_peak[i], res.ay_peak[i], res.t_first_jump[i] = f[k.R_AXP], f[k.R_AYP], f[k.R_TFJ]
        res.state[i] = f[k.R_X: k.R_AE + 1]
        res.s[i], res.sg[i], res.N[i], res.P[i], res.Nc[i] = f[k.R_S], f[k.R_SG], f[k.R_N], f[k.R_P], f[k.R_NC]
        res.t[i], res.e0[i] = f[k.R_T], f[k.R_E0]
        res.mode[i], res.n_slip[i], res.n_jump[i] = ri[r, k.I_MODE], ri[r, k.I_NSLIP], ri[r, k.I_NJUMP]
        stored = _stored_energy(params[r], int(res.mode[i]), float(res.sg[i]), res.state[i])
        res.energy[i] = (stored, f[k.R_EIN], f[k.R_EDISS], f[k.R_EREL])
        res.powers[i] = (f[k.R_PIN], f[k.R_PD])
        if kind[r] >= 2:
            if kind[r] == 4:
                res.drive_state[i] = tuple(float(v) for v in ds[r, :5])
            else:
                m = int(ds[r, 5])
                res.drive_state[i] = tuple(float(v) for v in ds[r, : 6 + 2 * m])
        if not np.all(np.isfinite(f[k.R_X: k.R_AE + 1])):
            res.status[i] = -1
            res.message[i] = (f"the state is not finite at t = {float(f[k.R_T])!r} s (the stepper raises "
                              "ZeroDivisionError or ValueError there)")
        for j, nm in enumerate(names):
            res.signals[nm][i] = rec[r, :, j]
    return retry


def _stored_energy(p, mode, sg, st):
    from .model import stored_energy

    x, vx, y, vy, xE, vE, xB = (float(v) for v in st[:7])
    return stored_energy(coeffs(p), mode, sg, x, vx, y, vy, xE, vE, xB)


# -- the API -------------------------------------------------------------------------------------
def run_many(params, commands=Command(), *, t_end: float, dt: float = 1e-3, record=(), record_every: int = 1,
             threads: int | None = None, engine: str = "auto") -> ManyResult:
    """Run every parameter set (a sequence of :class:`~wiper_model.params.WiperParameters`)
    from its static equilibrium to ``t_end`` with communication step ``dt``.

    ``commands``: one :class:`Command` for all runs or one per run.  ``record``: names from
    :data:`SIGNALS` to record every ``record_every`` steps (memory: ``8 n len(record) t_end /
    (dt record_every)`` bytes; none by default).  ``threads``: threads of the compiled engine
    (default all cores; small batches of runs on Python threads, the kernel releases the GIL;
    results do not depend on it).  ``engine``: ``"auto"`` (compiled if numba is installed, else
    the stepper), ``"numba"`` (compiled; EngineError without numba) or ``"stepper"``.

    A run that fails (too many switches in one substep, a drive that refuses the command) is
    returned with ``status -1`` and its ``message``; the other runs go on.
    """
    if engine not in ENGINES:
        raise EngineError(f"engine = {engine!r} is not allowed: must be one of {', '.join(ENGINES)}")
    params = list(params)
    n = len(params)
    n_steps = _span(t_end, dt)
    cmds = _commands(commands, n)
    names = _record_names(record)
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise EngineError(f"record_every = {record_every!r} is not allowed: must be a whole number >= 1")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise EngineError(f"threads = {threads!r} is not allowed: must be a whole number >= 1")
    n_rows = n_steps // record_every + 1
    res = _empty_result(n, float(t_end), float(dt), n_rows, names)
    res.time = (np.arange(n_rows) * record_every) * dt
    k = None
    if engine != "stepper":
        k = _kernel()
        if k is None and engine == "numba":
            raise EngineError("engine = 'numba' is not allowed here: numba is not installed (pip install -e '.[fast]')")
    slow = list(range(n)) if k is None else []
    if k is not None and n:
        idx = list(range(n))
        retry = _run_kernel(k, res, idx, params, cmds, n_steps, dt, names, record_every, threads)
        if retry:
            _say_once("capacity", f"wiper_model.engine: {len(retry)} run(s) with more than {k.MAX_ACTIVE} "
                                  "command changes in progress in the drive go through the pure-Python stepper")
            slow = [i for i, _, _ in retry]
    for i in slow:
        _run_stepper(res, i, params[i], cmds[i], n_steps, dt, names, record_every)
    res.info = {"n_steps": n_steps, "engine": "numba" if k is not None else "stepper",
                "threads": threads, "record": names, "record_every": record_every}
    return res
