"""Fixed-step integrator of the hybrid wiper model, owned by the FMU (docs/model.md).

The state and the loop.  :class:`WiperStepper` holds the state; :func:`run_step` is the loop of
one communication step, on plain floats and tuples: the substeps of the scheme
(:func:`~wiper_model.scheme.advance`), the mode's switching functions tested at each substep's
end, and a substep in which one fires handed to :func:`~wiper_model.events.switch_substep`.
The compiled engine (:mod:`wiper_model.engine`) compiles this same function.

The substep is at most ``solver.max_substep`` and at most ``OMEGA_H_MAX / omega_max`` of the
current parameters (``WiperParameters.substep_s``), so no parameter inside its declared range
can make the explicit scheme diverge.
In FLIGHT, in SLIP while the lip tip's speed is in the Stribeck zone
(:func:`~wiper_model.scheme.fine_slip_speed`), and for one period of the arm's stick x-mode after
every switch at which a force steps and every jump of the ideal drive's velocity, each substep is
cut into :func:`~wiper_model.scheme.fine_substeps` equal substeps (the accuracy rule of
:data:`~wiper_model.scheme.OMEGA_H_FINE`; the end of the window, ``t_fine``, is part of the state).

The energy accounts (``energy.input``, ``energy.dissipated``) integrate the input and
dissipated powers of :func:`~wiper_model.model.forces` with the trapezoidal rule over every
substep, each power evaluated where the forces are (the substep's end positions with the
predicted velocities ``v + h a``): the powers of the forces the integrator applies.  The balance
closes to O(h^2) as at the end state, and 2 to 2.5 times tighter (tests/test_wiper_contact_v2.py);
the contact and friction terms are never negative.  The stored energy released where a
constraint takes over at a switch (the lip tip caught, the lip spring let go at the start of a
flip) is booked as dissipated there.

Memory is O(1) per step: the stepper keeps the current state, counters, the peak-hold values
and the powers carried into the next substep, and records nothing.
"""
from __future__ import annotations

import math

from . import events as events_mod
from .drive import IDEAL, LINKAGE, SERVO, drive_at, drive_for, filter_at
from .events import EVENT_TOL_S, switch_substep
from .model import (
    FLIGHT, FLIP, SLIP, STICK, coeffs, equilibrium, flip_geometry, forces, friction_coefficient, lean_offset,
    lip_attitude, stored_energy,
)
from .outputs import OUTPUT_NAMES, OUTPUT_SPECS, OutputSpec, output_row
from .scheme import advance, base, fine_slip_speed, fine_substeps, fine_window

__all__ = ["WiperStepper", "OutputSpec", "OUTPUT_SPECS", "EVENT_TOL_S", "StepError", "run_step"]

_INF = math.inf


class StepError(ValueError):
    """A step request is invalid (names the argument, value and allowed range)."""


def run_step(c, kind, dp, ds, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt, axp, ayp, t, n, h, v_cmd, events,
             max_events):
    """One communication step: ``n`` substeps of ``h`` from time ``t`` with the command ``v_cmd`` held.

    ``st``: the state (:data:`~wiper_model.scheme.STATE`), ``(mode, s, sg)`` the discrete state, ``N,
    P, Nc`` the contact forces and ``pin0, pd0`` the powers at its start; ``acc = (e_in, e_diss,
    e_release, t_first_jump, t_fine)`` (``t_fine``: the end of the cut substeps after the last switch),
    ``cnt = (n_slip, n_jump)``, ``axp, ayp`` the peak-hold
    accelerations; drive ``kind`` with its parameters ``dp`` and state ``ds`` (:mod:`wiper_model.drive`;
    begun for this step by the caller); ``events``: None, or a list the switches are appended to.
    Returns ``(ok, t, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt, axp, ayp)`` at the step's end;
    ``ok`` is False (``t``: where) when a substep held more than ``max_events``
    (:data:`wiper_model.events.MAX_EVENTS_PER_SUBSTEP`) switches.

    The hot loop runs the substeps in one mode up to the step's end or to the first substep whose end
    fires a margin, which :func:`~wiper_model.events.switch_substep` then takes.  It is
    :func:`~wiper_model.scheme.advance` with the arithmetic of :func:`~wiper_model.model.forces` and
    :func:`~wiper_model.model.event_margins` inlined on plain floats, in their order
    (tests/test_wiper_model.py holds it equal to them at every substep).  Over the substeps without
    a switch the energy accounts' trapezoids are summed as h (the sum of the end powers) + h/2 (the
    first p0 - the last p1).  A run of cut substeps (``n_cut`` substeps of ``hk / n_cut`` for each
    substep ``hk``, in FLIGHT, in SLIP below ``v_fine`` and up to ``t_fine``) is the same loop with
    ``h = hk / n_cut``; it ends at the end of a substep of ``hk`` where none of these holds."""
    (m_x, m_y, k_x, c_x, k_t, k_n, c_n, k_y, c_y, th, tg, F_x0, F_y0, mu_k, mu_0, mu_s, v_s, N_lo, N_hi,
     w_drive, zeta_drive, servo, stribeck, m_l, c_t, l, flip, sin_f, cos_f, tan_f, inv_v_s, k_a, k_c, v_cut,
     neck, k_0, k_s, eps_s, th_s, c_s) = c
    if kind == IDEAL and st[7] != v_cmd:
        # the ideal drive: the base velocity jumps with the command; refresh the accelerations
        x, vx, y, vy, xE, vE, xB = st[0], st[1], st[2], st[3], st[4], st[5], st[6]
        ax, ay, aE, N, P, Nc, pin0, pd0, phi = forces(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, v_cmd, st[12])
        st = (x, vx, y, vy, xE, vE, xB, v_cmd, 0.0, ax, ay, aE, phi)
        acc = (acc[0], acc[1], acc[2], acc[3], t + fine_window(c))  # (the jump rings like a switch)
    hk = h  # the substep; where the rule cuts, r_fine substeps h = hk / r_fine (scheme.fine_substeps)
    r_fine = fine_substeps(c, hk)
    v_fine = fine_slip_speed(c)
    ideal = kind == IDEAL
    servo_drive = kind == SERVO
    slope = tg != 0.0
    spring_y = k_y != 0.0
    damp_y = c_y != 0.0
    i = n - n  # 0 as an int like n (numba would compile callees once more for a literal 0)
    j = i  # the substeps of h taken in the substep i of hk (0 < j < n_cut only inside a cut substep)
    n_cut = i + 1
    while i < n:
        if j == 0:
            n_cut = (r_fine if mode == FLIGHT or t + i * hk < acc[4] or mode == SLIP and abs(st[5]) < v_fine
                     else i - i + 1)
        h = hk / n_cut
        h2 = 0.5 * h * h
        hh = 0.5 * h
        x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, phi = st
        held = mode == STICK or mode == FLIP
        in_flip = mode == FLIP
        in_slip = mode == SLIP
        in_flight = mode == FLIGHT
        off = 0.0 if neck else lean_offset(c, sg)
        r = 0.0
        pin_a = pin0
        pd_a = pd0
        sum_in = 0.0
        sum_d = 0.0
        fired = False
        while i < n:
            t0 = t + i * hk + j * h  # this substep's start
            x1 = x + h * vx + h2 * ax
            y1 = y + h * vy + h2 * ay
            vxp = vx + h * ax
            vyp = vy + h * ay
            if held:
                xE1 = xE
                vEp = 0.0
            else:
                xE1 = xE + h * vE + h2 * aE
                vEp = vE + h * aE
            if ideal:
                xB1 = xB + h * v_cmd
                vB1 = v_cmd
                aB1 = 0.0
            elif servo_drive:
                xB1, vB1, aB1 = base(c, kind, dp, ds, v_cmd, xB, vB, aB, h, t0 + h)
            elif kind == LINKAGE:
                xB1, vB1, aB1 = drive_at(kind, dp, ds, t0 + h)
            else:  # (drive_at, without its dispatch)
                xB1, vB1, aB1 = filter_at(kind, dp, ds, t0 + h)
            # forces(c, mode, s, sg, x1, vxp, y1, vyp, xE1, vEp, xB1, vB1)
            if slope:
                u = y1 - tg * x1
                du = vyp - tg * vxp
            else:
                u = y1
                du = vyp
            d = -u
            dd = -du
            dl = d
            if neck:
                phi1, sp, cp, px, py, pE, cw = lip_attitude(c, not in_flight, x1, u, xE1, phi)
                if in_flight:
                    dl += l * (lip_attitude(c, True, x1, u, xE1, phi1)[2] - cos_f)
                d += l * (cp - cos_f)
                off = l * sp
            elif in_flip:
                gain, tphi = flip_geometry(c, x1, xE1)
                d += gain
                dd -= tphi * vxp
            Ns = k_n * d
            Nr = Ns + c_n * dd
            Nc1 = Nr if Nr < Ns else Ns
            if neck and in_flight:
                Ns = k_n * dl
                Nr = Ns + c_n * dd
                Nc1 = Nr if Nr < Ns else Ns
            N1 = 0.0 if in_flight or d <= 0.0 or Nr < 0.0 else Nr
            de = vxp + du * th - vB1
            Fa = k_x * (x1 + u * th - xB1) + c_x * de
            aE1 = 0.0
            pd1 = c_x * de * de
            if damp_y:
                pd1 += c_y * vyp * vyp
            if not in_flight and d > 0.0:
                pd1 += (N1 - Ns) * dd
            if in_flip:
                P1 = -N1 * tphi
            else:
                dv = vxp - vEp
                P1 = k_t * (x1 - off - xE1) + c_t * dv
                pd1 += c_t * dv * dv
                if neck and cw != 0.0:
                    r = cw * (px * vxp + py * vyp + pE * vEp)
                    P1 -= r * pE
                    pd1 += r * (px * vxp + py * vyp + pE * vEp)
                if in_slip:
                    av = abs(vEp)
                    mu = mu_k if av > v_cut else friction_coefficient(c, av)  # (its value above v_cut, without the call)
                    aE1 = (P1 - s * mu * N1) / m_l
                    pd1 += mu * N1 * av
                elif in_flight:
                    aE1 = P1 / m_l
            fx = -Fa - F_x0 - P1
            fy = -Fa * th
            if spring_y:
                kyu = k_y * u
                if slope:
                    fx += tg * (th * Fa + kyu - N1)
                fy -= kyu
            elif slope:
                fx += tg * (th * Fa - N1)
            if damp_y:
                fy -= c_y * vyp
            if neck and cw != 0.0:
                fx -= r * (px + pE)
                fy -= r * py
            ax1 = fx / m_x
            ay1 = (fy - F_y0 + N1) / m_y
            pin1 = -Fa * vB1 - F_x0 * vxp - F_y0 * vyp
            vE1 = 0.0 if held else vE + hh * (aE + aE1)
            # event_margins(c, mode, s, sg, x1, vE1, N1, P1, Nc1, xE1) all > 0
            if in_slip:
                ok = Nc1 - N_lo > 0.0 and s * vE1 > 0.0
            elif in_flight:
                ok = N_hi - Nc1 > 0.0
            elif in_flip:
                r = sg * (x1 - xE1) / l
                ok = Nc1 - N_lo > 0.0 and r + sin_f > 0.0 and sin_f - r > 0.0
            else:
                ok = Nc1 - N_lo > 0.0 and mu_s * N1 - abs(P1) > 0.0 and (not flip or sg * P1 + N1 * tan_f > 0.0)
            if not ok:
                fired = True
                break
            sum_in += pin1
            sum_d += pd1
            if ax1 > axp or -ax1 > axp:
                axp = abs(ax1)
            if ay1 > ayp or -ay1 > ayp:
                ayp = abs(ay1)
            # the substep's end becomes the next one's start
            vx = vx + hh * (ax + ax1)
            vy = vy + hh * (ay + ay1)
            x = x1
            y = y1
            xE = xE1
            vE = vE1
            xB = xB1
            vB = vB1
            aB = aB1
            ax = ax1
            ay = ay1
            aE = aE1
            if neck:
                phi = phi1
            N = N1
            P = P1
            Nc = Nc1
            pin0 = pin1
            pd0 = pd1
            j += 1
            if j == n_cut:
                j = 0
                i += 1
                if in_slip and (vE if vE >= 0.0 else -vE) < v_fine:
                    if n_cut < r_fine:
                        break  # into the Stribeck zone: cut
                elif n_cut > 1 and not in_flight and not t + i * hk < acc[4]:
                    break  # the cut ends: back to substeps of hk
        st = (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, phi)
        acc = (acc[0] + (h * sum_in + hh * (pin_a - pin0)), acc[1] + (h * sum_d + hh * (pd_a - pd0)), acc[2], acc[3],
               acc[4])
        if not fired:
            continue
        # a substep with a switch
        t0 = t + i * hk + j * h
        end = advance(c, kind, dp, ds, mode, s, sg, st, h, v_cmd, t0 + h)
        ok, t_sw, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt = switch_substep(
            c, kind, dp, ds, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt, t0, h, v_cmd, end, events,
            max_events)
        if not ok:
            return False, t_sw, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt, axp, ayp
        if abs(st[9]) > axp:
            axp = abs(st[9])
        if abs(st[10]) > ayp:
            ayp = abs(st[10])
        j += 1
        if j == n_cut:
            j = 0
            i += 1
    return True, t, mode, s, sg, st, N, P, Nc, pin0, pd0, acc, cnt, axp, ayp


def _check_step(dt, v_cmd):
    """Raise :class:`StepError` unless ``dt`` is a finite number > 0 and ``v_cmd`` a finite number."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
        raise StepError(f"dt = {dt!r} is not allowed: must be a finite number > 0 s")
    if not (isinstance(v_cmd, (int, float)) and math.isfinite(v_cmd)):
        raise StepError(f"v_cmd = {v_cmd!r} is not allowed: must be a finite number (m/s)")


def too_many_switches(h, t, max_events) -> str:
    """The message of a step refused for more than ``max_events`` switches in one substep of ``h`` at ``t``."""
    return (f"more than {max_events} contact switches inside one substep of {h!r} s at "
            f"t = {t!r} s: an accumulation of switches the model does not resolve; the step was not taken")


def substeps(dt, hmax):
    """``(n, h)``: a step ``dt`` split into ``n = ceil(dt / hmax)`` equal substeps ``h``."""
    n = max(1, math.ceil(dt / hmax - 1e-9))
    return n, dt / n


class WiperStepper:
    """Advance the wiper model by arbitrary steps with internal substeps.

    ``step(t, dt, v_cmd)`` holds the drive command constant over the step and
    splits it into ``ceil(dt / substep_s)`` equal substeps.  Starts (and :meth:`reset`
    returns) at the static equilibrium: base at rest at 0, lip stuck and unloaded on its
    +1 stop.
    """

    def __init__(self, params, record_events: bool = False):
        self.params = params
        #: ``(t, from_mode, to_mode)`` of every switch when ``record_events`` (else None)
        self.events = [] if record_events else None
        self._c = coeffs(params)
        if not self._c.N_lo > 0.0:  # (WiperParameters' ranges make it so)
            raise ValueError(f"N_lo = {self._c.N_lo!r} is not allowed: the stepper needs a lift-off threshold > 0")
        self._hmax = params.substep_s
        self._drive = drive_for(params)
        if self._drive is not None:
            self._kind, self._dp = self._drive.kind, self._drive.dp
        else:
            self._kind, self._dp = (SERVO if self._c.servo else IDEAL), (0.0,) * 10
        self._dt = self._n = self._h = None  # the last step's dt, its number of substeps and their size
        self.reset()

    # -- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the static equilibrium at ``t = 0``."""
        c = self._c
        x, y, _, xE, phi = equilibrium(c)
        self.t = 0.0
        self.mode, self.s, self.sg = STICK, 1.0, 1.0
        ax, ay, aE, N, P, Nc, p_in, p_d, phi = forces(c, STICK, 1.0, 1.0, x, 0.0, y, 0.0, xE, 0.0, 0.0, 0.0, phi)
        self._st = (x, 0.0, y, 0.0, xE, 0.0, 0.0, 0.0, 0.0, ax, ay, aE, phi)
        self.N, self.P, self.Nc = N, P, Nc
        self.n_slip = 0
        self.n_jump = 0
        self.t_first_jump = math.nan
        self.ax_peak = abs(ax)
        self.ay_peak = abs(ay)
        self.e_in = 0.0
        self.e_diss = 0.0
        self.e_release = 0.0
        self.t_fine = -math.inf  # the substeps are cut (scheme.fine_substeps) up to this time
        self._e0 = stored_energy(c, STICK, 1.0, x, 0.0, y, 0.0, xE, 0.0, 0.0, phi)
        self._pw = (p_in, p_d)
        if self._drive is not None:
            self._drive.reset()
        if self.events is not None:
            self.events.clear()

    def get_state(self) -> tuple:
        """A plain, picklable copy of the whole state (for FMU get/set state and rollback).

        ``(p_in, p_d)`` are the powers the energy accounts carry into the next substep (evaluated
        where the last forces were, not a function of the state alone); the last item is the end
        of the cut substeps after the last switch."""
        drive = self._drive.get_state() if self._drive is not None else None
        return (self.t, self._st, self.mode, self.s, self.sg, self.N, self.P, self.Nc, self.n_slip,
                self.n_jump, self.t_first_jump, self.ax_peak, self.ay_peak, self.e_in, self.e_diss,
                self.e_release, self._e0, drive, self._pw, self.t_fine)

    def set_state(self, state) -> None:
        """Restore a state returned by :meth:`get_state`."""
        (self.t, st, mode, self.s, self.sg, self.N, self.P, self.Nc, self.n_slip,
         self.n_jump, self.t_first_jump, self.ax_peak, self.ay_peak, self.e_in, self.e_diss,
         self.e_release, self._e0, drive, pw, self.t_fine) = state
        self.mode = int(mode)  # (an int, as the outputs need)
        self._st = tuple(float(v) for v in st)
        self._pw = (float(pw[0]), float(pw[1]))
        if self._drive is not None:
            self._drive.set_state(drive)

    # -- stepping ---------------------------------------------------------------------
    def step(self, t: float, dt: float, v_cmd: float) -> None:
        """Advance from time ``t`` by ``dt`` (s) with the drive command ``v_cmd`` (m/s) held."""
        if not (type(dt) is float and 0.0 < dt < _INF and type(v_cmd) is float and -_INF < v_cmd < _INF):
            _check_step(dt, v_cmd)  # the plain-float case above is the common one; this raises or passes
        if dt != self._dt:
            self._n, self._h = substeps(dt, self._hmax)
            self._dt = dt
        drv = self._drive
        if drv is not None:
            saved = drv.get_state()
            drv.begin(t, v_cmd)
            ds = drv.ds
        else:
            ds = ()
        events = self.events
        n_events = 0 if events is None else len(events)
        (ok, t_end, mode, s, sg, st, N, P, Nc, pin, pd, acc, cnt, axp, ayp) = run_step(
            self._c, self._kind, self._dp, ds, self.mode, self.s, self.sg, self._st, self.N, self.P, self.Nc,
            self._pw[0], self._pw[1], (self.e_in, self.e_diss, self.e_release, self.t_first_jump, self.t_fine),
            (self.n_slip, self.n_jump), self.ax_peak, self.ay_peak, t, self._n, self._h, v_cmd, events,
            events_mod.MAX_EVENTS_PER_SUBSTEP)
        if not ok:  # nothing of the step is kept
            if drv is not None:
                drv.set_state(saved)
            if events is not None:
                del events[n_events:]
            raise StepError(too_many_switches(self._h, t_end, events_mod.MAX_EVENTS_PER_SUBSTEP))
        self.mode, self.s, self.sg, self._st, self.N, self.P, self.Nc = mode, s, sg, st, N, P, Nc
        self._pw = (pin, pd)
        self.e_in, self.e_diss, self.e_release, self.t_first_jump, self.t_fine = acc
        self.n_slip, self.n_jump = cnt
        self.ax_peak, self.ay_peak = axp, ayp
        if drv is not None:
            drv.end(t + dt)
        self.t = t + dt

    # -- outputs ----------------------------------------------------------------------
    def energy(self) -> tuple:
        """``(stored, input, dissipated)`` in J; ``stored - stored(0) = input - dissipated``."""
        x, vx, y, vy, xE, vE, xB = self._st[:7]
        return (stored_energy(self._c, self.mode, self.sg, x, vx, y, vy, xE, vE, xB, self._st[12]), self.e_in,
                self.e_diss)

    def output_row(self) -> tuple:
        """The current outputs in :data:`OUTPUT_SPECS` order (the values :meth:`outputs` names;
        the Integer ones as ints)."""
        r = output_row(self._c, self.mode, self.sg, self._st, self.N, self.P, self.n_slip, self.n_jump,
                       self.ax_peak, self.ay_peak, self.e_in, self.e_diss)
        return r[:11] + (self.mode, r[12], self.n_slip, self.n_jump) + r[15:]

    def outputs(self) -> dict:
        """Current outputs keyed by :data:`OUTPUT_SPECS` names."""
        return dict(zip(OUTPUT_NAMES, self.output_row()))
