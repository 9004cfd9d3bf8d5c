"""In-process runs of the wiper core: a fixed-step loop around :class:`WiperStepper`."""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from .stepper import OUTPUT_SPECS, StepError, WiperStepper

__all__ = ["SimResult", "simulate", "command_samples"]


@dataclass
class SimResult:
    """Outputs sampled after every step: ``time[k] = (k+1)*dt``, plus ``time[0]`` = 0 initial row.

    ``outputs`` maps each :data:`OUTPUT_SPECS` name (and ``"drive.v_cmd"``, the command
    applied on the step that ends at that row; 0 on the initial row) to a numpy array.
    """

    time: np.ndarray
    outputs: dict
    params: object
    dt: float
    info: dict = field(default_factory=dict)

    def __getitem__(self, name):
        return self.outputs[name]


def command_samples(v_cmd, n: int, dt: float) -> np.ndarray:
    """The command on steps ``0..n-1``: a callable evaluated at ``i*dt``, or an array of ``n`` samples."""
    if callable(v_cmd):
        u = np.array([float(v_cmd(i * dt)) for i in range(n)])
    else:
        u = np.asarray(v_cmd, dtype=float)
        if u.shape != (n,):
            raise StepError(
                f"v_cmd has shape {u.shape}: must be a callable of t or an array of n = {n} samples "
                f"(one per step of dt = {dt!r} s up to t_end)"
            )
    if not np.all(np.isfinite(u)):
        k = int(np.flatnonzero(~np.isfinite(u))[0])
        raise StepError(f"v_cmd[{k}] = {float(u[k])!r} is not allowed: must be finite (m/s)")
    return u


def _check_span(t_end, dt):
    for name, v in (("t_end", t_end), ("dt", dt)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise StepError(f"{name} = {v!r} is not allowed: must be a finite number > 0 s")
    n = int(round(t_end / dt))
    if n < 1 or abs(n * dt - t_end) > 1e-9 * max(1.0, t_end):
        raise StepError(f"t_end = {t_end!r} is not allowed: must be a whole number of steps dt = {dt!r} s")
    return n


def simulate(params, v_cmd, t_end: float, dt: float = 1e-3, *, record_events: bool = False) -> SimResult:
    """Run the model from equilibrium to ``t_end`` with communication step ``dt``.

    ``v_cmd``: callable ``v_cmd(t)`` (evaluated at the start of each step and held)
    or an array with one sample per step.  Outputs are recorded after every step;
    with ``record_events`` the switch list ``(t, from_mode, to_mode)`` is in ``info["events"]``.
    """
    n = _check_span(t_end, dt)
    u = command_samples(v_cmd, n, dt)
    stepper = WiperStepper(params, record_events=record_events)
    names = [s.name for s in OUTPUT_SPECS]
    # each row packed as doubles (the cheapest float recorder in plain Python), one array at the end
    pack = struct.Struct(f"{len(names)}d").pack
    step, row = stepper.step, stepper.output_row
    packed = [pack(*row())]
    record = packed.append
    for i, v in enumerate(u.tolist()):
        step(i * dt, dt, v)
        record(pack(*row()))
    rows = np.frombuffer(b"".join(packed)).reshape(n + 1, len(names))
    out = {name: rows[:, j].copy() for j, name in enumerate(names)}
    for spec in OUTPUT_SPECS:
        if spec.type == "Integer":
            out[spec.name] = out[spec.name].astype(np.int64)
    out["drive.v_cmd"] = np.concatenate([[0.0], u])
    return SimResult(np.arange(n + 1) * dt, out, params, dt,
                     {"t_first_jump": stepper.t_first_jump, "solver": "stepper",
                      "max_substep_s": params.max_substep_s, "events": stepper.events})
