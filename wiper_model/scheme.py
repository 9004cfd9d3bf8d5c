"""One substep of the integration scheme, on plain floats (run by the stepper and compiled by the engine).

A one-evaluation velocity-Verlet (Newmark average-acceleration predictor):
``x1 = x + h v + h^2/2 a``, ``a1 = f(x1, v + h a)``, ``v1 = v + h/2 (a + a1)``; second order,
explicit, one force evaluation per substep.  The servo drive is integrated with the same scheme
(its jerk plays the role of the acceleration); the ramp, S-curve and linkage drives are evaluated
in closed form (:func:`wiper_model.drive.drive_at`).

A state ``st`` is a tuple of floats laid out as :data:`STATE`; the discrete state is ``(mode, s, sg)``.
``phi`` is the compliant lip's attitude where the last forces were evaluated (the start of the next
solve; 0 for the other lip models).
"""
from __future__ import annotations

import math

from .drive import IDEAL, SERVO, drive_at
from .model import FLIP, STICK, drive_jerk, forces

#: the continuous state, in the order of a state tuple ``st``
STATE = ("x", "vx", "y", "vy", "xE", "vE", "xB", "vB", "aB", "ax", "ay", "aE", "phi")
N_STATE = len(STATE)


def base(c, kind, dp, ds, v_cmd, xB, vB, aB, h, t1):
    """Arm base ``(xB, vB, aB)`` after ``h`` (ending at absolute time ``t1``) for drive ``kind``."""
    if kind == IDEAL:
        return xB + h * v_cmd, v_cmd, 0.0
    if kind == SERVO:
        h2 = 0.5 * h * h
        j0 = drive_jerk(c, v_cmd, vB, aB)
        vB1 = vB + h * aB + h2 * j0
        return xB + h * vB + h2 * aB, vB1, aB + 0.5 * h * (j0 + drive_jerk(c, v_cmd, vB1, aB + h * j0))
    return drive_at(kind, dp, ds, t1)


def advance(c, kind, dp, ds, mode, s, sg, st, h, v_cmd, t1):
    """One substep of size ``h`` from ``st`` in the discrete state ``(mode, s, sg)``, ending at ``t1``.

    Returns ``(state, N, P, Nc, p_in, p_d)`` at its end: the contact forces and the powers are those
    of the force evaluation (at the end positions with the predicted velocities ``v + h a``)."""
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, phi = st
    h2 = 0.5 * h * h
    hh = 0.5 * h
    x1 = x + h * vx + h2 * ax
    y1 = y + h * vy + h2 * ay
    vxp = vx + h * ax
    vyp = vy + h * ay
    held = mode == STICK or mode == FLIP
    if held:
        xE1 = xE
        vEp = 0.0
    else:
        xE1 = xE + h * vE + h2 * aE
        vEp = vE + h * aE
    xB1, vB1, aB1 = base(c, kind, dp, ds, v_cmd, xB, vB, aB, h, t1)
    ax1, ay1, aE1, N1, P1, Nc1, pin1, pd1, phi1 = forces(c, mode, s, sg, x1, vxp, y1, vyp, xE1, vEp, xB1, vB1, phi)
    vE1 = 0.0 if held else vE + hh * (aE + aE1)
    return ((x1, vx + hh * (ax + ax1), y1, vy + hh * (ay + ay1), xE1, vE1, xB1, vB1, aB1, ax1, ay1, aE1, phi1),
            N1, P1, Nc1, pin1, pd1)


#: The accuracy rule of the cut substeps (docs/model.md, "Accuracy at the default substep"): in
#: FLIGHT, in SLIP while the lip tip's speed is in the Stribeck zone (:data:`SLIP_FINE`), and for one
#: period of the arm's stick x-mode (:func:`fine_window`) after every switch at which a force steps
#: (:func:`~wiper_model.events.switch_substep`) and every jump of the ideal drive's velocity, each
#: substep ``h`` is taken as :func:`fine_substeps`
#: equal substeps, so that the lip tip's rate ``sqrt(k_t/m_lip)`` times the cut substep is at most
#: ``OMEGA_H_FINE`` (1.25e-5 s at the defaults: 8 cut substeps of the default 1e-4 s).
OMEGA_H_FINE = 0.03


def fine_substeps(c, h):
    """How many equal substeps a substep ``h`` is cut into where the rule cuts (1 where ``h`` is
    already fine enough)."""
    r = math.ceil(h * math.sqrt(c.k_t / c.m_l) / OMEGA_H_FINE - 1e-9)
    return r if r > 1 else 1


#: The Stribeck zone of the accuracy rule, in Stribeck speeds ``v_s``: in SLIP, substeps are cut
#: while the lip tip's speed is below ``SLIP_FINE v_s`` (:func:`fine_slip_speed`).  There the
#: curve's falling slope is a negative damping ``N |dmu/dv|`` on the tip (up to 2e4 1/s over
#: ``m_lip`` at the defaults): beyond ``2 v_s`` it is at most 8.5 % of its largest, and below the
#: tip's damper ``c_t`` at the defaults' normal force.
SLIP_FINE = 2.0


def fine_slip_speed(c):
    """The lip tip's slip speed (m/s) below which the substeps of SLIP are cut (0: never; the
    curve falls only where ``mu_0 > mu_k``)."""
    return SLIP_FINE * c.v_s if c.stribeck and c.mu_0 > c.mu_k else 0.0


def fine_window(c):
    """How long (s) after a switch the substeps are cut: one period ``2 pi sqrt(m_x/(k_x + k_t))`` of
    the arm's stick x-mode (10.6 ms at the defaults)."""
    return 2.0 * math.pi * math.sqrt(c.m_x / (c.k_x + c.k_t))
