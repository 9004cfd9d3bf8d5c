"""Fixed-step integrator of the hybrid wiper model, owned by the FMU (docs/model.md).

Scheme: a one-evaluation velocity-Verlet (Newmark average-acceleration predictor):
``x1 = x + h v + h^2/2 a``, ``a1 = f(x1, v + h a)``, ``v1 = v + h/2 (a + a1)``;
second order, explicit, one force evaluation per substep.  The servo drive is
integrated with the same scheme (its jerk plays the role of the acceleration); the
ramp and S-curve drives are evaluated in closed form (:mod:`wiper_model.drive`).

The substep is at most ``solver.max_substep`` and at most ``OMEGA_H_MAX / omega_max`` of the
current parameters (``WiperParameters.substep_s``), so no parameter inside its declared range
can make the explicit scheme diverge.

Mode switches (STICK / SLIP / FLIGHT / FLIP) are located inside the substep by regula falsi
(Illinois) on the switching functions of :func:`~wiper_model.model.event_margins`,
re-integrating from the substep start with the trial fraction of the step, to a time
tolerance of :data:`EVENT_TOL_S`; the state is switched there and the rest of the substep
continues in the new mode.  Nothing is smoothed.

The energy accounts (``energy.input``, ``energy.dissipated``) integrate the input and
dissipated powers of :func:`~wiper_model.model.powers` with the trapezoidal rule over every
substep, each power evaluated where the forces are (the substep's end positions with the
predicted velocities ``v + h a``): the powers of the forces the integrator applies, which also
reuses the force evaluation's terms.  The balance closes to O(h^2) as at the end state, and 2 to
2.5 times tighter (tests/test_wiper_contact_v2.py); the contact and friction terms are never
negative.  The stored energy released where a constraint takes over at a switch (the lip tip
caught, the lip spring let go at the start of a flip) is booked as dissipated there.

Memory is O(1) per step: the stepper keeps the current state, counters, the peak-hold values
and the powers carried into the next substep, and records nothing.

Speed: the hot loop (``_SEGMENT_TEMPLATE``) is one template folded per mode and drive by
:mod:`wiper_model._specialise` and unrolled by two.  A substep with a switch (``_substep_switch``)
locates it with the mode's switch locator (``_LOCATE_TEMPLATE``, folded the same way: the margins,
and the regula falsi on the terms of ``forces`` the located margin needs) and advances to it and
on from it with the hot loops; it matches the generic path (``_substep_generic`` on
:func:`~wiper_model.model.forces`) bit for bit.  The switch itself (``_switch_powers``) evaluates the
stored energy and the new mode's forces and powers with templates folded the same way
(``_STORED_TEMPLATE``, ``_FORCES_POWERS_TEMPLATE``), and ``output_row`` the mode's folded stored
energy with the other outputs' constants kept: the model's functions' bits.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

from ._specialise import specialise
from .drive import drive_for
from .model import (
    FLIGHT, FLIP, MODE_NAMES, SLIP, STICK, coeffs, diagnostics, drive_jerk, equilibrium, event_margins,
    forces, lean_offset, lip_angle, powers, stored_energy, switch_mode,
)

__all__ = ["WiperStepper", "OutputSpec", "OUTPUT_SPECS", "EVENT_TOL_S", "StepError", "MAX_EVENTS_PER_SUBSTEP"]

#: Switch times are located to this tolerance (s).
EVENT_TOL_S = 1e-10
#: More switches than this inside one substep is an accumulation the model does not resolve:
#: the step is refused (StepError) rather than finished in a wrong mode.
MAX_EVENTS_PER_SUBSTEP = 64
_INF = math.inf


class StepError(ValueError):
    """A step request is invalid (names the argument, value and allowed range)."""


class OutputSpec(NamedTuple):
    name: str
    unit: str
    type: str  # "Real" or "Integer"
    description: str


#: Outputs of :meth:`WiperStepper.outputs`, in this order (also FMU outputs and CSV columns).
OUTPUT_SPECS: tuple[OutputSpec, ...] = (
    OutputSpec("blade.x", "m", "Real", "arm tip (rubber-neck rotation centre) position x_A along the wiping direction"),
    OutputSpec("blade.y", "m", "Real", "arm tip position y_A normal to the glass, positive away from it"),
    OutputSpec("blade.vx", "m/s", "Real", "arm tip velocity dx_A/dt"),
    OutputSpec("blade.vy", "m/s", "Real", "arm tip velocity dy_A/dt"),
    OutputSpec("blade.ax", "m/s2", "Real", "arm tip acceleration d2x_A/dt2 (the paper's x noise signal)"),
    OutputSpec("blade.ay", "m/s2", "Real", "arm tip acceleration d2y_A/dt2 (the paper's y noise signal)"),
    OutputSpec("blade.theta_a", "rad", "Real", "rubber neck rotation theta_a = P l / k_a"),
    OutputSpec("blade.delta_c", "m", "Real", "lip bending deflection delta_c = P / k_c"),
    OutputSpec("arm.deflection", "m", "Real", "arm spring extension e = x_A + (y_A - theta_G x_A) tan(theta_H) - x_B"),
    OutputSpec("contact.N", "N", "Real", "normal contact force of the glass on the lip (0 in flight)"),
    OutputSpec("contact.P", "N", "Real", "tangential lip force P on the arm (positive towards -x)"),
    OutputSpec("contact.mode", "", "Integer", "contact mode: 0 stick, 1 slip, 2 flight (blade jump), 3 flip (the lip rotates through upright with its tip held)"),
    OutputSpec("contact.x_E", "m", "Real", "lip tip (contact point) position on the glass"),
    OutputSpec("contact.n_slip", "", "Integer", "number of stick-to-slip transitions since reset"),
    OutputSpec("contact.n_jump", "", "Integer", "number of lift-offs (entries into flight) since reset"),
    OutputSpec("drive.x", "m", "Real", "arm base position x_B"),
    OutputSpec("drive.v", "m/s", "Real", "arm base velocity v_B (follows the command through the drive)"),
    OutputSpec("drive.a", "m/s2", "Real", "arm base acceleration"),
    OutputSpec("blade.ax_peak", "m/s2", "Real", "peak |d2x_A/dt2| over every internal substep since reset"),
    OutputSpec("blade.ay_peak", "m/s2", "Real", "peak |d2y_A/dt2| over every internal substep since reset"),
    OutputSpec("contact.v_slip", "m/s", "Real", "velocity of the lip contact point relative to the glass (0 while held)"),
    OutputSpec("contact.lip_angle", "rad", "Real", "lip attitude phi from the glass normal, positive trailing a +x motion (+-theta_F on its stops)"),
    OutputSpec("energy.stored", "J", "Real", "kinetic plus elastic energy of arm, lip and contact"),
    OutputSpec("energy.input", "J", "Real", "cumulative work of the drive and the preloads since reset"),
    OutputSpec("energy.dissipated", "J", "Real", "cumulative friction, damping and release losses since reset"),
)
_OUTPUT_NAMES = tuple(spec.name for spec in OUTPUT_SPECS)


def _base(c, drv, v_cmd, xB, vB, aB, h, t1):
    """Arm base ``(xB, vB, aB)`` after ``h`` (ending at absolute time ``t1``)."""
    if drv is not None:
        return drv.at(t1)
    if c.servo:
        j0 = drive_jerk(c, v_cmd, vB, aB)
        return (xB + h * vB + 0.5 * h * h * aB, vB + h * aB + 0.5 * h * h * j0,
                aB + 0.5 * h * (j0 + drive_jerk(c, v_cmd, vB + h * aB + 0.5 * h * h * j0, aB + h * j0)))
    return xB + h * v_cmd, v_cmd, 0.0


def _advance(c, disc, st, h, v_cmd, drv, t1):
    """One substep of size ``h`` from ``st = (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE)``
    in the discrete state ``disc = (mode, s, sg)``.  Returns ``(state, N, P, Nc, pred)`` at its end;
    ``pred = (x, vx, y, vy, xE, vE, xB, vB)`` is the predicted state the forces were evaluated at
    (the end positions and the predicted velocities), where the powers are evaluated too."""
    mode, s, sg = disc
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
    h2 = 0.5 * h * h
    hh = 0.5 * h
    x1 = x + h * vx + h2 * ax
    y1 = y + h * vy + h2 * ay
    vxp = vx + h * ax
    vyp = vy + h * ay
    held = mode == STICK or mode == FLIP
    if held:
        xE1, vEp = xE, 0.0
    else:
        xE1, vEp = xE + h * vE + h2 * aE, vE + h * aE
    xB1, vB1, aB1 = _base(c, drv, v_cmd, xB, vB, aB, h, t1)
    ax1, ay1, aE1, N1, P1, Nc1 = forces(c, mode, s, sg, x1, vxp, y1, vyp, xE1, vEp, xB1, vB1)
    return ((x1, vx + hh * (ax + ax1), y1, vy + hh * (ay + ay1), xE1, 0.0 if held else vE + hh * (aE + aE1),
             xB1, vB1, aB1, ax1, ay1, aE1), N1, P1, Nc1, (x1, vxp, y1, vyp, xE1, vEp, xB1, vB1))


def _advance_powers(c, disc, st, h, v_cmd, drv, t1):
    """:func:`_advance` and the powers where its forces were evaluated: ``(state, N, P, Nc, pred, p_in, p_d)``."""
    at = _advance(c, disc, st, h, v_cmd, drv, t1)
    return at + _powers(c, disc, at[4], at[1], at[2])


def _margins(c, disc, st, N, P, Nc):
    mode, s, sg = disc
    return event_margins(c, mode, s, sg, st[0], st[5], N, P, Nc, st[4])


def _powers(c, disc, st, N, P):
    mode, s, sg = disc
    x, vx, y, vy, xE, vE, xB, vB = st[:8]
    return powers(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, N, P)


def _stored(c, disc, st):
    mode, _, sg = disc
    x, vx, y, vy, xE, vE, xB = st[:7]
    return stored_energy(c, mode, sg, x, vx, y, vy, xE, vE, xB)


def _advance_margin(c, disc, st, h, v_cmd, drv, t0, which):
    """``(_advance over h from t0, margin which at its end)``: a trial of :func:`_locate`."""
    at = _advance(c, disc, st, h, v_cmd, drv, t0 + h)
    st1, N1, P1, Nc1, _ = at
    return at, _margins(c, disc, st1, N1, P1, Nc1)[which][0]


def _locate(c, disc, st, h, v_cmd, drv, t0, g0, g1, which, end):
    """Fraction ``theta`` of the substep where margin ``which`` crosses zero (triggered side), and
    ``_advance`` to it.  ``end`` is ``_advance`` over the whole substep (``theta = 1``)."""
    lo, hi, glo, ghi = 0.0, 1.0, g0, g1
    at_hi = end
    side = 0
    tol = EVENT_TOL_S / h
    # converged when the bracket is below the time tolerance, or when the triggered end is
    # within round-off of the switching surface (Illinois may keep one end fixed)
    gtol = 1e-13 * max(abs(g0), abs(g1))
    for _ in range(80):
        if hi - lo <= tol or -gtol <= ghi <= 0.0 and side == -1:
            break
        th = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not lo < th < hi:
            th = 0.5 * (lo + hi)
        at, g = _advance_margin(c, disc, st, th * h, v_cmd, drv, t0, which)
        if g <= 0.0:
            hi, ghi, at_hi = th, g, at
            if side == -1:
                glo *= 0.5
            side = -1
        else:
            lo, glo = th, g
            if side == 1:
                ghi *= 0.5
            side = 1
    return hi, at_hi


def _check_step(dt, v_cmd):
    """Raise :class:`StepError` unless ``dt`` is a finite number > 0 and ``v_cmd`` a finite number."""
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
        raise StepError(f"dt = {dt!r} is not allowed: must be a finite number > 0 s")
    if not (isinstance(v_cmd, (int, float)) and math.isfinite(v_cmd)):
        raise StepError(f"v_cmd = {v_cmd!r} is not allowed: must be a finite number (m/s)")


#: The first lines of every template below: ``make`` binds one stepper's coefficients (the order of
#: :func:`_loop_config`'s ``k``) to the names the template uses.
_MAKE_HEAD = '''
def make(k, drv_at):
    (m_x, m_y, k_x, c_x, k_t, k_n, c_n, k_y, c_y, th, tg, F_x0, F_y0, mu_s, N_lo, N_hi, m_l, c_t,
     tan_f, mu_k, dmu, ivs, v_cut, l_lip, sin_f, cos_f, w2, zw2, nk_n) = k
'''

# The hot loop.  ``segment`` runs substeps ``i .. n-1`` of one step (size ``h``, starting at ``t0``)
# in one mode and returns at the step's end or before the first substep whose end would fire a
# margin of the mode (the caller takes that substep: _substep_switch).  It is _advance, forces,
# event_margins and powers inlined on plain floats, with the same arithmetic in the same order
# (tests/test_wiper_model.py checks it is bit-identical to the generic path; the numba kernel
# wiper_model/_engine_kernel.py ports its arithmetic, with the powers after the margin test
# where this has them before it: the same bits, tests/test_wiper_engine.py).  This is a template: _segment_maker folds
# the flags (one MODE_* true; the drive: DRIVE_TABLE, DRIVE_SERVO or neither for the ideal drive;
# the _OPTIONS) out of it with wiper_model._specialise, so a substep runs no mode, drive or
# option test.  ``make`` binds one stepper's coefficients (:class:`_Segments`).
_SEGMENT_TEMPLATE = _MAKE_HEAD + '''\
    exp, sqrt = math_exp, math_sqrt

    def segment(st, i, n, h, t0, v_cmd, s_, sg, N, P, Nc, axp, ayp, e_in, e_diss, pin0, pd0):
        h2 = 0.5 * h * h
        hh = 0.5 * h
        x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
        off = sg * l_lip * sin_f if LIP_FLIP else 0.0
        # the energy accounts' trapezoids: the sums of the substeps' end powers, formed at the end
        pin_a, pd_a, sum_in, sum_d = pin0, pd0, 0.0, 0.0
        trial = None
        if DRIVE_SERVO:
            wv = w2 * (v_cmd - vB)  # the jerk's velocity term at the substep's start
        elif not DRIVE_TABLE:
            hv = h * v_cmd  # the ideal drive's base displacement per substep
        while i < n:
            x1 = x + h * vx + h2 * ax
            y1 = y + h * vy + h2 * ay
            if DRIVE_TABLE:
                xB1, vB1, aB1 = drv_at(t0 + i * h + h)
            elif DRIVE_SERVO:
                j0 = wv - zw2 * aB
                xB1 = xB + h * vB + h2 * aB
                vB1 = vB + h * aB + h2 * j0
                wv = w2 * (v_cmd - vB1)
                aB1 = aB + hh * (j0 + (wv - zw2 * (aB + h * j0)))
            else:
                xB1 = xB + hv
                vB1 = v_cmd
                aB1 = 0.0
            vxp = vx + h * ax
            vyp = vy + h * ay
            if MODE_STICK or MODE_FLIP:
                xE1 = xE
                vEp = 0.0
            else:
                xE1 = xE + h * vE + h2 * aE
                vEp = vE + h * aE
            if GLASS_SLOPE:
                u = y1 - tg * x1
                du = vyp - tg * vxp
            else:  # flat glass, tg = 0 (the same values but for the sign of an exact zero)
                u = y1
                du = vyp
            if MODE_FLIP:
                sphi = (x1 - xE1) / l_lip
                cphi = sqrt(max(0.0, 1.0 - sphi * sphi))
                tphi = sphi / cphi
                dflip = -u + l_lip * (cphi - cos_f)
                Ns = k_n * dflip
                ddf = -du - tphi * vxp
                Nr = Ns + c_n * ddf
            else:
                Ns = nk_n * u  # k_n * -u
                Nr = Ns - c_n * du
            Nc1 = Nr if Nr < Ns else Ns
            # The contact force N1 is max(0, Nr) in contact (0 where d <= 0).  Wherever no margin
            # fires it is Nr: every margin of a contact mode first needs Nc1 = min(Nr, Ns) > N_lo > 0,
            # so d > 0 and Nr > 0.  The loop clips it only in the trial a switching substep hands on.
            if MODE_FLIGHT:
                N1 = 0.0
            else:
                N1 = Nr
            de = vxp + du * th - vB1
            Fa = k_x * (x1 + u * th - xB1) + c_x * de
            if MODE_FLIP:
                P1 = -N1 * tphi
            else:
                if MODE_STICK:
                    dv = vxp  # vxp - vEp, vEp = 0.0
                else:
                    dv = vxp - vEp
                if LIP_FLIP:
                    P1 = k_t * (x1 - off - xE1) + c_t * dv
                else:  # off = 0.0
                    P1 = k_t * (x1 - xE1) + c_t * dv
            if MODE_STICK or MODE_FLIP:
                aE1 = 0.0
            elif MODE_SLIP:
                if STRIBECK:
                    if vEp > v_cut or vEp < -v_cut:
                        mu = mu_k  # what the curve rounds to there (_stribeck_cut)
                    else:
                        r = vEp * ivs
                        mu = mu_k + dmu * exp(-r * r)
                else:
                    mu = mu_k
                aE1 = (P1 - s_ * mu * N1) / m_l
            else:
                aE1 = P1 / m_l
            Fth = Fa * th
            # the arm's normal spring k_y and damper c_y, and the slope terms, only where they are
            # not zero (dropping a zero term gives the same values but for the sign of an exact zero)
            if ARM_Y_SPRING:
                kyu = k_y * u
            if GLASS_SLOPE and ARM_Y_SPRING:
                ax1 = (-Fa - F_x0 - P1 + tg * (Fth + kyu - N1)) / m_x
            elif GLASS_SLOPE:
                ax1 = (-Fa - F_x0 - P1 + tg * (Fth - N1)) / m_x
            else:
                ax1 = (-Fa - F_x0 - P1) / m_x
            if ARM_Y_SPRING and ARM_Y_DAMPER:
                ay1 = (-Fth - kyu - c_y * vyp - F_y0 + N1) / m_y
            elif ARM_Y_SPRING:
                ay1 = (-Fth - kyu - F_y0 + N1) / m_y
            elif ARM_Y_DAMPER:
                ay1 = (-Fth - c_y * vyp - F_y0 + N1) / m_y
            else:
                ay1 = (-Fth - F_y0 + N1) / m_y
            vx1 = vx + hh * (ax + ax1)
            if MODE_STICK or MODE_FLIP:
                vE1 = 0.0
            else:
                vE1 = vE + hh * (aE + aE1)
            # input and dissipated power where the forces were evaluated (model.powers at the
            # predicted state: the end positions, the predicted velocities)
            pin1 = -Fa * vB1 - F_x0 * vxp - F_y0 * vyp
            if ARM_Y_DAMPER:
                pd1 = c_x * de * de + c_y * vyp * vyp
            else:  # + 0.0 exactly
                pd1 = c_x * de * de
            # the contact damper's power where d > 0, as everywhere here but in flight (below)
            if MODE_FLIP:
                pd1 += (N1 - Ns) * ddf
            else:
                if not MODE_FLIGHT:
                    pd1 -= (N1 - Ns) * du
                pd1 += c_t * dv * dv
            if MODE_SLIP:
                pd1 += mu * N1 * (vEp if vEp > 0.0 else -vEp)  # abs(vEp), without the call
            # the mode's margins at the substep's end (model.event_margins)
            if MODE_STICK:
                ok = (Nc1 - N_lo > 0.0 and mu_s * N1 - abs(P1) > 0.0
                      and (not LIP_FLIP or sg * P1 + N1 * tan_f > 0.0))
            elif MODE_SLIP:
                ok = Nc1 - N_lo > 0.0 and s_ * vE1 > 0.0
            elif MODE_FLIP:
                rr = sg * (x1 - xE1) / l_lip
                ok = Nc1 - N_lo > 0.0 and rr + sin_f > 0.0 and sin_f - rr > 0.0
            else:
                ok = N_hi - Nc1 > 0.0
            vy1 = vy + hh * (ay + ay1)
            if not ok:
                # a switch: _substep_switch takes the substep, from this trial (= _advance's and the
                # powers at its end) unless the contact force had to be clipped (then it integrates
                # the substep again)
                if MODE_FLIP:
                    clipped = dflip <= 0.0 or Nr < 0.0
                elif MODE_FLIGHT:
                    clipped = False
                else:
                    clipped = u >= 0.0 or Nr < 0.0
                if not clipped:
                    trial = ((x1, vx1, y1, vy1, xE1, vE1, xB1, vB1, aB1, ax1, ay1, aE1), N1, P1, Nc1,
                             (x1, vxp, y1, vyp, xE1, vEp, xB1, vB1), pin1, pd1)
                break
            sum_in += pin1
            sum_d += pd1
            if ax1 > axp or -ax1 > axp:
                axp = abs(ax1)
            if ay1 > ayp or -ay1 > ayp:
                ayp = abs(ay1)
            # the commit: the substep's end becomes the next one's start (specialise unrolls the
            # loop by two, swapping these names in the second copy, so this runs only on exit)
            x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, N, P, Nc, pin0, pd0 = (
                x1, vx1, y1, vy1, xE1, vE1, xB1, vB1, aB1, ax1, ay1, aE1, N1, P1, Nc1, pin1, pd1)
            i += 1
        # sum over the substeps of h/2 (p0 + p1) = h (sum of the end powers) + h/2 (first p0 - last p1)
        e_in += h * sum_in + hh * (pin_a - pin0)
        e_diss += h * sum_d + hh * (pd_a - pd0)
        return i, (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE), N, P, Nc, axp, ayp, e_in, e_diss, pin0, pd0, trial

    return segment
'''

# The switch locator.  ``locate`` finds the first margin of one mode to fire inside a substep of size
# ``h`` from ``st`` (``end``: _advance over it, as _advance_powers gives it) and where: ``(theta, k)``,
# or ``(2.0, -1)`` if none fires.  It is _margins and _locate inlined on plain floats, each trial
# computing only the terms of forces its margin needs (they need neither the arm spring nor the
# drive), with the same arithmetic in the same order; folded per mode and option like the hot loop
# (tests/test_wiper_model.py checks it against _locate on the full _advance, bit for bit).
_LOCATE_TEMPLATE = _MAKE_HEAD + '''\
    exp, sqrt = math_exp, math_sqrt
    n_margins = (3 if LIP_FLIP else 2) if MODE_STICK else 2 if MODE_SLIP else 3 if MODE_FLIP else 1

    def margin(which, s_, sg, x, vE, N, P, Nc, xE):
        """margin ``which`` of the mode (model.event_margins)"""
        if MODE_FLIGHT:
            return N_hi - Nc
        if which == 0:
            return Nc - N_lo
        if MODE_STICK:
            return mu_s * N - abs(P) if which == 1 else sg * P + N * tan_f
        if MODE_SLIP:
            return s_ * vE
        r = sg * (x - xE) / l_lip
        return r + sin_f if which == 1 else sin_f - r

    def locate(st, h, s_, sg, N0, P0, Nc0, end):
        x, vx, y, vy, xE, vE, _, _, _, ax, ay, aE = st
        st1, N1, P1, Nc1 = end[:4]
        off = sg * l_lip * sin_f if LIP_FLIP else 0.0  # (lean_offset)
        best, best_k = 2.0, -1
        for which in range(n_margins):
            g1 = margin(which, s_, sg, st1[0], st1[5], N1, P1, Nc1, st1[4])
            if not g1 <= 0.0:
                continue
            g0 = margin(which, s_, sg, x, vE, N0, P0, Nc0, xE)
            if 0.0 > g0:
                g0 = 0.0
            # _locate: regula falsi (Illinois) on margin which
            lo, hi, glo, ghi = 0.0, 1.0, g0, g1
            side = 0
            tol = EVENT_TOL_S / h
            gtol = 1e-13 * max(abs(g0), abs(g1))
            for _ in range(80):
                if hi - lo <= tol or -gtol <= ghi <= 0.0 and side == -1:
                    break
                t = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
                if not lo < t < hi:
                    t = 0.5 * (lo + hi)
                # margin which at the end of _advance over t h
                ht = t * h
                h2 = 0.5 * ht * ht
                x1 = x + ht * vx + h2 * ax
                vxp = vx + ht * ax
                if MODE_STICK or MODE_FLIP:
                    xE1, vEp = xE, 0.0
                else:
                    xE1, vEp = xE + ht * vE + h2 * aE, vE + ht * aE
                if MODE_FLIP and which:  # the lip's attitude on either stop
                    g = margin(which, s_, sg, x1, 0.0, 0.0, 0.0, 0.0, xE1)
                else:
                    u = (y + ht * vy + h2 * ay) - tg * x1
                    d = -u
                    dd = -((vy + ht * ay) - tg * vxp)
                    if MODE_FLIP:  # (model.flip_geometry)
                        sphi = (x1 - xE1) / l_lip
                        cphi = sqrt(max(0.0, 1.0 - sphi * sphi))
                        d += l_lip * (cphi - cos_f)
                        dd -= sphi / cphi * vxp
                    Ns = k_n * d
                    Nr = Ns + c_n * dd
                    if which == 0:
                        g = margin(0, s_, sg, x1, 0.0, 0.0, 0.0, Nr if Nr < Ns else Ns, xE1)
                    else:
                        N = 0.0 if d <= 0.0 or Nr < 0.0 else Nr
                        P = k_t * (x1 - off - xE1) + c_t * (vxp - vEp)
                        if MODE_SLIP:  # s vE at the end
                            if not STRIBECK:  # (model.friction_coefficient at abs(vEp))
                                mu = mu_k
                            elif vEp > v_cut or vEp < -v_cut:
                                mu = mu_k  # what the curve rounds to there (_stribeck_cut)
                            else:
                                r = vEp * ivs
                                mu = mu_k + dmu * exp(-r * r)
                            aE1 = (P - s_ * mu * N) / m_l
                            g = margin(which, s_, sg, x1, vE + 0.5 * ht * (aE + aE1), N, P, 0.0, xE1)
                        else:
                            g = margin(which, s_, sg, x1, 0.0, N, P, 0.0, xE1)
                if g <= 0.0:
                    hi, ghi = t, g
                    if side == -1:
                        glo *= 0.5
                    side = -1
                else:
                    lo, glo = t, g
                    if side == 1:
                        ghi *= 0.5
                    side = 1
            if best_k < 0 or hi < best:
                best, best_k = hi, which
        return best, best_k

    return locate
'''

# The stored energy.  ``stored`` is model.stored_energy of one mode on plain floats, with the same
# arithmetic in the same order, folded per mode and option like the hot loop and bound to one
# stepper's coefficients (:class:`_StoredEnergies`): what output_row and _switch evaluate
# (tests/test_wiper_model.py checks it against stored_energy, bit for bit).
_STORED_TEMPLATE = _MAKE_HEAD + '''\
    sqrt = math_sqrt
    hk_t, hk_n = 0.5 * k_t, 0.5 * k_n  # (0.5 * k * q * q is (0.5 * k) * q * q)

    def stored(sg, x, vx, y, vy, xE, vE, xB):
        u = y - tg * x
        e = x + u * th - xB
        E = 0.5 * (m_x * vx * vx + m_y * vy * vy + m_l * vE * vE + k_x * e * e + k_y * u * u)
        d = -u
        if MODE_FLIP:  # (model.flip_geometry)
            sphi = (x - xE) / l_lip
            cphi = sqrt(max(0.0, 1.0 - sphi * sphi))
            d += l_lip * (cphi - cos_f)
        else:
            if LIP_FLIP:
                q = x - sg * l_lip * sin_f - xE  # (model.lean_offset)
            else:  # x - 0.0 is x, every bit
                q = x - xE
            E += hk_t * q * q
        if not MODE_FLIGHT and d > 0.0:
            E += hk_n * d * d
        return E

    return stored
'''

# The forces and powers at a switch.  ``forces_powers`` is model.forces of one mode and then model.powers
# at the same state with the contact forces forces gives, on plain floats, each with its arithmetic in
# its order, powers taking the terms they share from forces (the same expressions of the same values):
# the new mode's evaluation at a switch (_switch_powers).  Folded per mode and option like the hot loop
# (tests/test_wiper_model.py checks it against forces and powers, bit for bit).
_FORCES_POWERS_TEMPLATE = _MAKE_HEAD + '''\
    exp, sqrt = math_exp, math_sqrt

    def forces_powers(s, sg, x, vx, y, vy, xE, vE, xB, vB):
        # model.forces: (ax, ay, aE, N, P, Nc)
        u = y - tg * x
        du = vy - tg * vx
        d = -u
        dd = -du
        if MODE_FLIP:  # (model.flip_geometry)
            sphi = (x - xE) / l_lip
            cphi = sqrt(max(0.0, 1.0 - sphi * sphi))
            tphi = sphi / cphi
            d += l_lip * (cphi - cos_f)
            dd -= tphi * vx
        Ns = k_n * d
        Nr = Ns + c_n * dd
        Nc = Nr if Nr < Ns else Ns
        if MODE_FLIGHT:
            N = 0.0
        else:
            N = 0.0 if d <= 0.0 or Nr < 0.0 else Nr
        de = vx + du * th - vB
        Fa = k_x * (x + u * th - xB) + c_x * de
        if MODE_FLIP:
            P = -N * tphi
            aE = 0.0
        else:
            dv = vx - vE
            if LIP_FLIP:
                P = k_t * (x - sg * l_lip * sin_f - xE) + c_t * dv  # (model.lean_offset)
            else:  # x - 0.0 is x, every bit
                P = k_t * (x - xE) + c_t * dv
            if MODE_SLIP:
                if STRIBECK:  # (model.friction_coefficient at abs(vE))
                    r = abs(vE) * ivs
                    mu = mu_k + dmu * exp(-r * r)
                else:
                    mu = mu_k
                aE = (P - s * mu * N) / m_l
            elif MODE_FLIGHT:
                aE = P / m_l
            else:
                aE = 0.0
        kyu = k_y * u
        fy = -Fa * th - kyu - c_y * vy - F_y0 + N
        ax = (-Fa - F_x0 - P + tg * (th * Fa + kyu - N)) / m_x
        ay = fy / m_y
        # model.powers at the same state with these N, P: (p_in, p_d)
        p_in = -Fa * vB - F_x0 * vx - F_y0 * vy
        p_d = c_x * de * de + c_y * vy * vy
        if not MODE_FLIGHT and d > 0.0:
            p_d += (N - Ns) * dd
        if not MODE_FLIP:
            p_d += c_t * dv * dv
            if MODE_SLIP:
                p_d += mu * N * abs(vE)
        return ax, ay, aE, N, P, Nc, p_in, p_d

    return forces_powers
'''

_MODES = (STICK, SLIP, FLIGHT, FLIP)
#: the template's option flags: the Stribeck curve, the lip flip model, a sloped glass and the
#: arm's normal spring and damper (each false folds away terms that are zero)
_OPTIONS = ("STRIBECK", "LIP_FLIP", "GLASS_SLOPE", "ARM_Y_SPRING", "ARM_Y_DAMPER")


def _flags(mode: int, drive: str, options: tuple) -> dict:
    """The template's flags for ``mode``, ``drive`` ("table", "servo" or "ideal") and ``options``
    (the names of the :data:`_OPTIONS` that are true)."""
    flags = {"MODE_STICK": mode == STICK, "MODE_SLIP": mode == SLIP, "MODE_FLIGHT": mode == FLIGHT,
             "MODE_FLIP": mode == FLIP, "DRIVE_TABLE": drive == "table", "DRIVE_SERVO": drive == "servo"}
    flags.update({name: name in options for name in _OPTIONS})
    return flags


#: what the template's ``make`` needs besides its coefficients
_TEMPLATE_NAMESPACE = {"math_exp": math.exp, "math_sqrt": math.sqrt}


@functools.lru_cache(maxsize=None)
def _segment_maker(mode: int, drive: str, options: tuple):
    """``make(k, drv_at)`` of the hot loop folded for :func:`_flags` (compiled once per process)."""
    name = f"<wiper_model.stepper hot loop: {MODE_NAMES[mode]}, {drive} drive, {'+'.join(options) or 'no options'}>"
    return specialise(_SEGMENT_TEMPLATE, _flags(mode, drive, options), name, _TEMPLATE_NAMESPACE, unroll=True)["make"]


@functools.lru_cache(maxsize=None)
def _locate_maker(mode: int, drive: str, options: tuple):
    """``make(k, drv_at)`` of the switch locator folded for :func:`_flags` (compiled once per process)."""
    name = f"<wiper_model.stepper switch locator: {MODE_NAMES[mode]}, {'+'.join(options) or 'no options'}>"
    ns = dict(_TEMPLATE_NAMESPACE, EVENT_TOL_S=EVENT_TOL_S)
    return specialise(_LOCATE_TEMPLATE, _flags(mode, drive, options), name, ns)["make"]


@functools.lru_cache(maxsize=None)
def _stored_maker(mode: int, drive: str, options: tuple):
    """``make(k, drv_at)`` of the stored energy folded for :func:`_flags` (compiled once per process)."""
    name = f"<wiper_model.stepper stored energy: {MODE_NAMES[mode]}, {'+'.join(options) or 'no options'}>"
    return specialise(_STORED_TEMPLATE, _flags(mode, drive, options), name, _TEMPLATE_NAMESPACE)["make"]


@functools.lru_cache(maxsize=None)
def _forces_powers_maker(mode: int, drive: str, options: tuple):
    """``make(k, drv_at)`` of the forces and powers folded for :func:`_flags` (compiled once per process)."""
    name = f"<wiper_model.stepper forces and powers: {MODE_NAMES[mode]}, {'+'.join(options) or 'no options'}>"
    return specialise(_FORCES_POWERS_TEMPLATE, _flags(mode, drive, options), name, _TEMPLATE_NAMESPACE)["make"]


def _stribeck_cut(c) -> float:
    """The slip speed above which ``mu_k + (mu_0 - mu_k) exp(-(v/v_s)^2)`` rounds to ``mu_k`` exactly.

    There the Stribeck term is below an eighth of an ulp of ``mu_k`` (with the rounding of exp, the
    product, the log and the square root, below half the spacing of the floats next to ``mu_k``),
    so the hot loop may skip the exp and get the same bits (a slip faster than about 6 ``v_s``)."""
    dmu = abs(c.mu_0 - c.mu_k)
    if not c.mu_k > 0.0 or dmu == 0.0:
        return math.inf
    return math.sqrt(math.log(8.0 * dmu / math.ulp(c.mu_k))) * c.v_s * (1.0 + 1e-9)


def _loop_config(c, drv) -> tuple:
    """``(drive, options, k, drv_at)``: the hot loop's variant and its ``make`` arguments for
    coefficients ``c`` and drive ``drv``."""
    drive = "table" if drv is not None else "servo" if c.servo else "ideal"
    on = {"STRIBECK": c.stribeck, "LIP_FLIP": c.flip, "GLASS_SLOPE": c.theta_g != 0.0,
          "ARM_Y_SPRING": c.k_y != 0.0, "ARM_Y_DAMPER": c.c_y != 0.0}
    options = tuple(name for name in _OPTIONS if on[name])
    w = c.w_drive
    k = (c.m_x, c.m_y, c.k_x, c.c_x, c.k_t, c.k_n, c.c_n, c.k_y, c.c_y, c.tan_h, c.theta_g, c.F_x0, c.F_y0,
         c.mu_s, c.N_lo, c.N_hi, c.m_l, c.c_t, c.tan_f, c.mu_k, c.mu_0 - c.mu_k, c.inv_v_s, _stribeck_cut(c),
         c.l, c.sin_f, c.cos_f, w * w, 2.0 * c.zeta_drive * w, -c.k_n)
    return drive, options, k, drv.at if drv is not None else None


class _Segments(dict):
    """The hot loop of each mode (keyed by mode) bound to coefficients ``c`` and drive ``drv``,
    each made (and on its first use in the process compiled, ~20 ms) when the mode is first entered."""

    maker = staticmethod(_segment_maker)

    def __init__(self, c, drv):
        super().__init__()
        if not c.N_lo > 0.0:  # (the hot loops rely on it; WiperParameters' ranges make it so)
            raise ValueError(f"N_lo = {c.N_lo!r} is not allowed: the hot loop needs a lift-off threshold > 0")
        self.drive, self.options, self.k, self.drv_at = _loop_config(c, drv)

    def __missing__(self, mode):
        seg = self[mode] = self.maker(mode, self.drive, self.options)(self.k, self.drv_at)
        return seg


class _Locators(_Segments):
    """The switch locator of each mode, like :class:`_Segments`."""

    maker = staticmethod(_locate_maker)


class _StoredEnergies(_Segments):
    """The stored energy of each mode, like :class:`_Segments`."""

    maker = staticmethod(_stored_maker)


class _ForcesPowers(_Segments):
    """The forces and powers of each mode, like :class:`_Segments`."""

    maker = staticmethod(_forces_powers_maker)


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
        self._hmax = params.substep_s
        self._drive = drive_for(params)
        self._segments = _Segments(self._c, self._drive)
        self._locators = _Locators(self._c, self._drive)
        self._stored_e = _StoredEnergies(self._c, self._drive)
        self._forces_powers = _ForcesPowers(self._c, self._drive)
        # output_row's constants: diagnostics' parameters and lip_angle's lean off FLIP
        self._diag = (params.l, params.k_a, params.k_c, params.theta_G, params.tan_h)
        self._lean_phi = math.asin(self._c.sin_f) if self._c.flip else None
        self._ideal = self._drive is None and not self._c.servo
        self._dt = self._n = self._h = None  # the last step's dt, its number of substeps and their size
        self.reset()

    # -- state ------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the static equilibrium at ``t = 0``."""
        c = self._c
        x, y, _ = equilibrium(c)
        self.t = 0.0
        self.mode, self.s, self.sg = STICK, 1.0, 1.0
        xE = x - lean_offset(c, 1.0)
        ax, ay, aE, N, P, Nc = forces(c, STICK, 1.0, 1.0, x, 0.0, y, 0.0, xE, 0.0, 0.0, 0.0)
        self._st = (x, 0.0, y, 0.0, xE, 0.0, 0.0, 0.0, 0.0, ax, ay, aE)
        self.N, self.P, self.Nc = N, P, Nc
        self.n_slip = 0
        self.n_jump = 0
        self.t_first_jump = math.nan
        self.ax_peak = abs(ax)
        self.ay_peak = abs(ay)
        self.e_in = 0.0
        self.e_diss = 0.0
        self.e_release = 0.0
        self._e0 = _stored(c, (STICK, 1.0, 1.0), self._st)
        self._pw = _powers(c, (STICK, 1.0, 1.0), self._st, N, P)
        if self._drive is not None:
            self._drive.reset()
        if self.events is not None:
            self.events.clear()

    def get_state(self) -> tuple:
        """A plain, picklable copy of the whole state (for FMU get/set state and rollback).

        The last item is ``(p_in, p_d)``, the powers the energy accounts carry into the next
        substep (evaluated where the last forces were, not a function of the state alone)."""
        drive = self._drive.get_state() if self._drive is not None else None
        return (self.t, self._st, self.mode, self.s, self.sg, self.N, self.P, self.Nc, self.n_slip,
                self.n_jump, self.t_first_jump, self.ax_peak, self.ay_peak, self.e_in, self.e_diss,
                self.e_release, self._e0, drive, self._pw)

    def set_state(self, state) -> None:
        """Restore a state returned by :meth:`get_state`."""
        (self.t, st, mode, self.s, self.sg, self.N, self.P, self.Nc, self.n_slip,
         self.n_jump, self.t_first_jump, self.ax_peak, self.ay_peak, self.e_in, self.e_diss,
         self.e_release, self._e0, drive, pw) = state
        self.mode = int(mode)  # (an int, as the outputs and the hot loops' index need)
        self._st = tuple(float(v) for v in st)
        self._pw = (float(pw[0]), float(pw[1]))
        if self._drive is not None:
            self._drive.set_state(drive)

    # -- stepping ---------------------------------------------------------------------
    def _switch(self, st, t_event, k, N, P):
        """Apply the switch of margin ``k`` at state ``st`` (contact forces ``N, P``); returns
        ``(state, N, P, Nc, release)``: the state with the new mode's accelerations and forces, and
        the stored energy that the switch removes (booked in ``e_release``; the caller books it as
        dissipated)."""
        c = self._c
        x, vx, y, vy, xE, vE, xB, vB, aB, _, _, _ = st
        e_before = stored_energy(c, self.mode, self.sg, x, vx, y, vy, xE, vE, xB)
        mode, s, sg, xE, vE = self._switch_mode(st, t_event, k, N, P)
        ax, ay, aE, N, P, Nc = forces(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB)
        release = e_before - stored_energy(c, mode, sg, x, vx, y, vy, xE, vE, xB)
        self.e_release += release
        return (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE), N, P, Nc, release

    def _switch_powers(self, st, t_event, k, N, P):
        """:meth:`_switch` and the powers after it, ``(state, N, P, Nc, release, p_in, p_d)``, on the
        modes' folded stored energies and forces and powers: the same bits as :meth:`_switch` and
        :func:`~wiper_model.model.powers` at its state."""
        x, vx, y, vy, xE, vE, xB, vB, aB, _, _, _ = st
        stored = self._stored_e
        e_before = stored[self.mode](self.sg, x, vx, y, vy, xE, vE, xB)
        mode, s, sg, xE, vE = self._switch_mode(st, t_event, k, N, P)
        ax, ay, aE, N, P, Nc, p_in, p_d = self._forces_powers[mode](s, sg, x, vx, y, vy, xE, vE, xB, vB)
        release = e_before - stored[mode](sg, x, vx, y, vy, xE, vE, xB)
        self.e_release += release
        return (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE), N, P, Nc, release, p_in, p_d

    def _switch_mode(self, st, t_event, k, N, P):
        """The discrete state after margin ``k`` fired at state ``st`` (:func:`~wiper_model.model.switch_mode`),
        taken with its counters and event; returns ``(mode, s, sg, xE, vE)``."""
        mode0 = self.mode
        mode, s, sg, xE, vE = switch_mode(self._c, mode0, self.s, self.sg, k, st[0], st[1], st[4], st[5], N, P)
        if mode == FLIGHT and mode0 != FLIGHT:
            self.n_jump += 1
            if self.n_jump == 1:
                self.t_first_jump = t_event
        elif mode == SLIP and mode0 == STICK:
            self.n_slip += 1
        if self.events is not None:
            self.events.append((t_event, mode0, mode))
        self.mode, self.s, self.sg = mode, s, sg
        return mode, s, sg, xE, vE

    def step(self, t: float, dt: float, v_cmd: float) -> None:
        """Advance from time ``t`` by ``dt`` (s) with the drive command ``v_cmd`` (m/s) held."""
        if not (type(dt) is float and 0.0 < dt < _INF and type(v_cmd) is float and -_INF < v_cmd < _INF):
            _check_step(dt, v_cmd)  # the plain-float case above is the common one; this raises or passes
        if dt != self._dt:
            n = max(1, math.ceil(dt / self._hmax - 1e-9))
            self._dt, self._n, self._h = dt, n, dt / n
        n, h = self._n, self._h
        drv = self._drive
        st = self._st
        N, P, Nc = self.N, self.P, self.Nc
        if drv is not None:
            drv.begin(t, v_cmd)
        elif self._ideal and st[7] != v_cmd:
            # ideal drive: the base velocity jumps with the command; refresh the accelerations.
            x, vx, y, vy, xE, vE, xB, _, aB, _, _, _ = st
            ax, ay, aE, N, P, Nc = forces(self._c, self.mode, self.s, self.sg, x, vx, y, vy, xE, vE, xB, v_cmd)
            st = (x, vx, y, vy, xE, vE, xB, v_cmd, 0.0, ax, ay, aE)
        if st is self._st:
            pin0, pd0 = self._pw  # the powers at the step's start, kept from the last step
        else:  # the refreshed state's
            pin0, pd0 = _powers(self._c, (self.mode, self.s, self.sg), st, N, P)
        axp, ayp = self.ax_peak, self.ay_peak
        e_in, e_diss = self.e_in, self.e_diss
        segments = self._segments
        i = 0
        while True:
            # the hot loop of the current mode, up to the step's end or a substep with a switch
            i, st, N, P, Nc, axp, ayp, e_in, e_diss, pin0, pd0, trial = segments[self.mode](
                st, i, n, h, t, v_cmd, self.s, self.sg, N, P, Nc, axp, ayp, e_in, e_diss, pin0, pd0)
            if i == n:
                break
            # a substep with a switch
            st, N, P, Nc, e_in, e_diss, pin0, pd0 = self._substep_switch(
                st, t + i * h, h, v_cmd, N, P, Nc, e_in, e_diss, pin0, pd0, trial)
            if abs(st[9]) > axp:
                axp = abs(st[9])
            if abs(st[10]) > ayp:
                ayp = abs(st[10])
            i += 1
            if i == n:
                break
        self.N, self.P, self.Nc = N, P, Nc
        self._st = st
        self.ax_peak, self.ay_peak = axp, ayp
        self.e_in, self.e_diss = e_in, e_diss
        self._pw = (pin0, pd0)
        if drv is not None:
            drv.end(t + dt)
        self.t = t + dt

    def _substep_switch(self, st, t, h, v_cmd, N, P, Nc, e_in, e_diss, pin0, pd0, end):
        """One substep with a switch, as step() takes it, from state ``st`` (contact forces ``N, P,
        Nc``; energy accounts ``e_in, e_diss``; powers ``pin0, pd0``; ``end``: the hot loop's
        ``trial``).  Returns ``(state, N, P, Nc, e_in, e_diss, pin, pd)`` at the substep's end.
        It is the generic path (:meth:`_substep_generic`) with the switches found by the mode's
        locator (:data:`_LOCATE_TEMPLATE`) and the substep advanced to them and on after them by the
        mode's hot loop; the same bits."""
        c = self._c
        drv = self._drive
        segments, locators = self._segments, self._locators
        remaining = h
        for n in range(MAX_EVENTS_PER_SUBSTEP):
            mode, s, sg = self.mode, self.s, self.sg
            if end is None:  # the hot loop clipped the contact force: _advance integrates it
                end = _advance_powers(c, (mode, s, sg), st, remaining, v_cmd, drv, t + remaining)
            th, k = locators[mode](st, remaining, s, sg, N, P, Nc, end)
            if k < 0:  # no switch in the rest of the substep
                st1, N1, P1, Nc1, _, pin1, pd1 = end
                return (st1, N1, P1, Nc1, e_in + 0.5 * remaining * (pin0 + pin1),
                        e_diss + 0.5 * remaining * (pd0 + pd1), pin1, pd1)
            hh = th * remaining
            if th != 1.0:  # _advance to the switch: the hot loop's substep of hh, which stops there
                end = segments[mode](st, 0, 1, hh, t, v_cmd, s, sg, N, P, Nc, 0.0, 0.0, 0.0, 0.0, pin0, pd0)[11]
                if end is None:
                    end = _advance_powers(c, (mode, s, sg), st, hh, v_cmd, drv, t + hh)
            st, N, P, _, _, pin1, pd1 = end  # the state at the switch
            e_in += 0.5 * hh * (pin0 + pin1)
            e_diss += 0.5 * hh * (pd0 + pd1)
            t += hh
            st, N, P, Nc, release, pin0, pd0 = self._switch_powers(st, t, k, N, P)
            e_diss += release
            mode, s, sg = self.mode, self.s, self.sg
            remaining -= hh
            if remaining <= EVENT_TOL_S or n + 1 == MAX_EVENTS_PER_SUBSTEP:  # (_substep_generic stops there too)
                break
            # the rest of the substep: the new mode's hot loop, to its end or to the next switch
            i, st1, N1, P1, Nc1, _, _, _, _, pin1, pd1, end = segments[mode](
                st, 0, 1, remaining, t, v_cmd, s, sg, N, P, Nc, 0.0, 0.0, 0.0, 0.0, pin0, pd0)
            if i == 1:
                return (st1, N1, P1, Nc1, e_in + 0.5 * remaining * (pin0 + pin1),
                        e_diss + 0.5 * remaining * (pd0 + pd1), pin1, pd1)
        if remaining <= EVENT_TOL_S:
            return st, N, P, Nc, e_in, e_diss, pin0, pd0
        raise StepError(
            f"more than {MAX_EVENTS_PER_SUBSTEP} contact switches inside one substep of {h!r} s at "
            f"t = {t!r} s: an accumulation of switches the model does not resolve; the step was not taken")

    def _substep_generic(self, st, t, h, v_cmd, pin0, pd0):
        """One substep on the generic path (the reference of step()'s, on :mod:`~wiper_model.model`'s
        functions): locate and apply every switch inside it.

        Returns the state at the substep's end; its contact forces are in ``self.N, P, Nc`` and
        its powers in ``self._pw``."""
        c = self._c
        drv = self._drive
        remaining = h
        for _ in range(MAX_EVENTS_PER_SUBSTEP):
            disc = (self.mode, self.s, self.sg)
            end = _advance(c, disc, st, remaining, v_cmd, drv, t + remaining)
            st1, N1, P1, Nc1, pred = end
            g1 = _margins(c, disc, st1, N1, P1, Nc1)
            g0 = None
            best = None
            for k, (g, _) in enumerate(g1):
                if g <= 0.0:
                    if g0 is None:
                        g0 = _margins(c, disc, st, self.N, self.P, self.Nc)
                    th, at = _locate(c, disc, st, remaining, v_cmd, drv, t, max(g0[k][0], 0.0), g, k, end)
                    if best is None or th < best[0]:
                        best = (th, k, at)
            if best is None:
                pin1, pd1 = self._pw = _powers(c, disc, pred, N1, P1)
                self.e_in += 0.5 * remaining * (pin0 + pin1)
                self.e_diss += 0.5 * remaining * (pd0 + pd1)
                self.N, self.P, self.Nc = N1, P1, Nc1
                return st1
            th, k, (st_e, self.N, self.P, self.Nc, pred) = best  # the state at the switch (from _locate)
            hh = th * remaining
            pin1, pd1 = _powers(c, disc, pred, self.N, self.P)
            self.e_in += 0.5 * hh * (pin0 + pin1)
            self.e_diss += 0.5 * hh * (pd0 + pd1)
            t += hh
            st, self.N, self.P, self.Nc, release = self._switch(st_e, t, k, self.N, self.P)
            self.e_diss += release
            pin0, pd0 = self._pw = _powers(c, (self.mode, self.s, self.sg), st, self.N, self.P)
            remaining -= hh
            if remaining <= EVENT_TOL_S:
                return st
        raise StepError(
            f"more than {MAX_EVENTS_PER_SUBSTEP} contact switches inside one substep of {h!r} s at "
            f"t = {t!r} s: an accumulation of switches the model does not resolve; the step was not taken")

    # -- outputs ----------------------------------------------------------------------
    def energy(self) -> tuple:
        """``(stored, input, dissipated)`` in J; ``stored - stored(0) = input - dissipated``."""
        st = self._st
        return _stored(self._c, (self.mode, self.s, self.sg), st), self.e_in, self.e_diss

    def output_row(self) -> tuple:
        """The current outputs in :data:`OUTPUT_SPECS` order (the values :meth:`outputs` names).

        :meth:`_output_row_generic` on the model's functions, with their constants kept: diagnostics'
        arithmetic on its parameters, lip_angle's ``asin`` of the lean off FLIP, the mode's folded
        stored energy (the same bits, tests/test_wiper_model.py)."""
        x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = self._st
        P, mode, sg = self.P, self.mode, self.sg
        l, k_a, k_c, theta_G, tan_h = self._diag
        if mode == FLIP:
            phi = lip_angle(self._c, mode, sg, x, xE)
        else:
            lean = self._lean_phi
            phi = 0.0 if lean is None else sg * lean
        return (x, y, vx, vy, ax, ay, P * l / k_a, P / k_c, x + (y - theta_G * x) * tan_h - xB, self.N, P, mode,
                xE, self.n_slip, self.n_jump, xB, vB, aB, self.ax_peak, self.ay_peak, vE, phi,
                self._stored_e[mode](sg, x, vx, y, vy, xE, vE, xB), self.e_in, self.e_diss)

    def _output_row_generic(self) -> tuple:
        """:meth:`output_row` on the model's functions (its reference)."""
        x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = self._st
        c, P, mode, sg = self._c, self.P, self.mode, self.sg
        theta_a, delta_c, e = diagnostics(self.params, x, y, xB, P)
        return (x, y, vx, vy, ax, ay, theta_a, delta_c, e, self.N, P, mode, xE, self.n_slip,
                self.n_jump, xB, vB, aB, self.ax_peak, self.ay_peak, vE, lip_angle(c, mode, sg, x, xE),
                stored_energy(c, mode, sg, x, vx, y, vy, xE, vE, xB), self.e_in, self.e_diss)

    def outputs(self) -> dict:
        """Current outputs keyed by :data:`OUTPUT_SPECS` names."""
        return dict(zip(_OUTPUT_NAMES, self.output_row()))
