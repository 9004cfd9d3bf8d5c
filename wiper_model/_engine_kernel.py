"""The compiled kernel of :mod:`wiper_model.engine` (numba; imported only through the engine).

A line-by-line port of :class:`~wiper_model.stepper.WiperStepper` (``step``'s inlined hot loop,
``_substep_generic``, ``_locate``, ``_switch``, ``_advance``, ``_base``) and of the equations of
:mod:`wiper_model.model` (``forces``, ``powers``, ``stored_energy``, ``event_margins``,
``switch_mode``) and :mod:`wiper_model.drive` (the ramp, S-curve and linkage drives), with the
same arithmetic in the same order, so a run gives the stepper's numbers bit for bit (fastmath
off; tests/test_wiper_engine.py checks it).  Keep the two in step: a change to the stepper's
arithmetic is a change here.

Layout: one run's coefficients are a float row ``c`` indexed by the constants below (the fields
of :class:`~wiper_model.model.Coeffs` in order, then ``k_a``, ``k_c``); the drive's parameters a
row ``dp``; the drive's state a row ``ds`` laid out as the drive's ``get_state()`` tuple.
"""
from __future__ import annotations

import math
import os
import tempfile

import numba
import numpy as np
from numba import njit

from .drive import RAMP_EDGE

# -- coefficient row ---------------------------------------------------------------------------
(M_X, M_Y, K_X, C_X, K_T, K_N, C_N, K_Y, C_Y, TAN_H, THETA_G, F_X0, F_Y0, MU_K, MU_0, MU_S, V_S,
 N_LO, N_HI, W_DRIVE, ZETA_DRIVE, SERVO, STRIBECK, M_L, C_T, L, FLIP_ON, SIN_F, COS_F, TAN_F,
 INV_V_S, K_A, K_C) = range(33)
N_COEF = 33

# -- drives ------------------------------------------------------------------------------------
IDEAL, SERVO_DRIVE, RAMP, SCURVE, LINKAGE = 0, 1, 2, 3, 4
#: ``dp`` row: t_rev, then the linkage's consts (a, d, b2, c2, cmb, r0x, r0y, k) and w_per_v
DP_T_REV, DP_A, DP_D, DP_B2, DP_C2, DP_CMB, DP_R0X, DP_R0Y, DP_K, DP_WPV = range(10)
N_DP = 10
#: the ramp / S-curve drives keep at most this many command changes in progress
MAX_ACTIVE = 256
N_DS = 6 + 2 * MAX_ACTIVE

# -- modes, results ----------------------------------------------------------------------------
STICK, SLIP, FLIGHT, FLIP = 0, 1, 2, 3
TWO_PI = 2.0 * math.pi

#: float results per run
(R_AXP, R_AYP, R_TFJ, R_X, R_VX, R_Y, R_VY, R_XE, R_VE, R_XB, R_VB, R_AB, R_AX, R_AY, R_AE, R_S,
 R_SG, R_N, R_P, R_NC, R_EIN, R_EDISS, R_EREL, R_E0, R_T, R_ERR_T, R_ERR_H, R_PIN, R_PD) = range(29)
N_RF = 29
#: integer results per run: status (0 ok, 1 too many switches in a substep, 2 too many command
#: changes in progress for the compiled drive), mode, n_slip, n_jump
I_STATUS, I_MODE, I_NSLIP, I_NJUMP = range(4)
N_RI = 4
ST_OK, ST_EVENTS, ST_CAPACITY = 0, 1, 2

#: recordable signals: OUTPUT_SPECS in order, then command.u and drive.v_cmd
N_OUTPUTS = 25
SIG_U, SIG_VCMD = 25, 26


def cache_enabled() -> bool:
    """Compiled kernels are cached when numba's cache folder can be written (else compiled per process)."""
    path = numba.config.CACHE_DIR
    if not path:
        return False
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


CACHE = cache_enabled()
_jit = njit(cache=CACHE, fastmath=False, error_model="numpy", nogil=True)


# -- equations (wiper_model.model) -------------------------------------------------------------
@_jit
def _pymax0(v):
    """Python's ``max(0.0, v)``: the first argument unless a later one is strictly greater."""
    return v if v > 0.0 else 0.0


@_jit
def _forces(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB):
    tg = c[THETA_G]
    th = c[TAN_H]
    u = y - tg * x
    du = vy - tg * vx
    d = -u
    dd = -du
    tphi = 0.0
    if mode == FLIP:
        sphi = (x - xE) / c[L]
        cphi = math.sqrt(_pymax0(1.0 - sphi * sphi))
        tphi = sphi / cphi
        d += c[L] * (cphi - c[COS_F])
        dd -= tphi * vx
    Nr = c[K_N] * d + c[C_N] * dd
    Ns = c[K_N] * d
    Nc = Nr if Nr < Ns else Ns
    N = 0.0 if mode == FLIGHT or d <= 0.0 or Nr < 0.0 else Nr
    Fa = c[K_X] * (x + u * th - xB) + c[C_X] * (vx + du * th - vB)
    aE = 0.0
    if mode == FLIP:
        P = -N * tphi
    else:
        off = sg * c[L] * c[SIN_F] if c[FLIP_ON] != 0.0 else 0.0
        P = c[K_T] * (x - off - xE) + c[C_T] * (vx - vE)
        if mode == SLIP:
            if c[STRIBECK] != 0.0:
                r = abs(vE) * c[INV_V_S]
                mu = c[MU_K] + (c[MU_0] - c[MU_K]) * math.exp(-r * r)
            else:
                mu = c[MU_K]
            aE = (P - s * mu * N) / c[M_L]
        elif mode == FLIGHT:
            aE = P / c[M_L]
    fy = -Fa * th - c[K_Y] * u - c[C_Y] * vy - c[F_Y0] + N
    ax = (-Fa - c[F_X0] - P + tg * (th * Fa + c[K_Y] * u - N)) / c[M_X]
    ay = fy / c[M_Y]
    return ax, ay, aE, N, P, Nc


@_jit
def _powers(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, N, P):
    tg = c[THETA_G]
    th = c[TAN_H]
    u = y - tg * x
    du = vy - tg * vx
    de = vx + du * th - vB
    Fa = c[K_X] * (x + u * th - xB) + c[C_X] * de
    p_in = -Fa * vB - c[F_X0] * vx - c[F_Y0] * vy
    p_d = c[C_X] * de * de + c[C_Y] * vy * vy
    if mode != FLIGHT:
        d = -u
        dd = -du
        if mode == FLIP:
            sphi = (x - xE) / c[L]
            cphi = math.sqrt(_pymax0(1.0 - sphi * sphi))
            d += c[L] * (cphi - c[COS_F])
            dd -= sphi / cphi * vx
        if d > 0.0:
            p_d += (N - c[K_N] * d) * dd
    if mode != FLIP:
        dv = vx - vE
        p_d += c[C_T] * dv * dv
        if mode == SLIP:
            if c[STRIBECK] != 0.0:
                r = abs(vE) * c[INV_V_S]
                mu = c[MU_K] + (c[MU_0] - c[MU_K]) * math.exp(-r * r)
            else:
                mu = c[MU_K]
            p_d += mu * N * abs(vE)
    return p_in, p_d


@_jit
def _stored(c, mode, sg, x, vx, y, vy, xE, vE, xB):
    tg = c[THETA_G]
    u = y - tg * x
    e = x + u * c[TAN_H] - xB
    E = 0.5 * (c[M_X] * vx * vx + c[M_Y] * vy * vy + c[M_L] * vE * vE + c[K_X] * e * e + c[K_Y] * u * u)
    d = -u
    if mode == FLIP:
        sphi = (x - xE) / c[L]
        d += c[L] * (math.sqrt(_pymax0(1.0 - sphi * sphi)) - c[COS_F])
    else:
        off = sg * c[L] * c[SIN_F] if c[FLIP_ON] != 0.0 else 0.0
        q = x - off - xE
        E += 0.5 * c[K_T] * q * q
    if mode != FLIGHT and d > 0.0:
        E += 0.5 * c[K_N] * d * d
    return E


@_jit
def _n_margins(c, mode):
    if mode == STICK:
        return 3 if c[FLIP_ON] != 0.0 else 2
    if mode == SLIP:
        return 2
    if mode == FLIP:
        return 3
    return 1


@_jit
def _margin(c, mode, s, sg, x, vE, N, P, Nc, xE, k):
    """Margin ``k`` of :func:`wiper_model.model.event_margins`."""
    if mode == STICK:
        if k == 0:
            return Nc - c[N_LO]
        if k == 1:
            return c[MU_S] * N - abs(P)
        return sg * P + N * c[TAN_F]
    if mode == SLIP:
        if k == 0:
            return Nc - c[N_LO]
        return s * vE
    if mode == FLIP:
        if k == 0:
            return Nc - c[N_LO]
        r = sg * (x - xE) / c[L]
        if k == 1:
            return r + c[SIN_F]
        return c[SIN_F] - r
    return c[N_HI] - Nc


@_jit
def _target(mode, k):
    """The target mode of margin ``k`` of ``mode``."""
    if mode == STICK:
        return FLIGHT if k == 0 else (SLIP if k == 1 else FLIP)
    if mode == SLIP:
        return FLIGHT if k == 0 else STICK
    if mode == FLIP:
        return FLIGHT if k == 0 else STICK
    return STICK


@_jit
def _switch_mode(c, mode, s, sg, k, x, vx, xE, vE, N, P):
    """:func:`wiper_model.model.switch_mode`: ``(mode, s, sg, xE, vE)``."""
    if mode == FLIGHT:
        if vE != 0.0:
            return SLIP, (1.0 if vE > 0.0 else -1.0), sg, xE, vE
        return STICK, s, sg, xE, 0.0
    target = _target(mode, k)
    flip = c[FLIP_ON] != 0.0
    if target == FLIGHT:
        if mode == FLIP:
            sg = 1.0 if x - xE >= 0.0 else -1.0
            off = sg * c[L] * c[SIN_F] if flip else 0.0
            return FLIGHT, s, sg, x - off, 0.0
        return FLIGHT, s, sg, xE, vE
    if mode == FLIP:
        if k == 1:
            sg = -sg
        off = sg * c[L] * c[SIN_F] if flip else 0.0
        return STICK, s, sg, x - off, 0.0
    if target == FLIP:
        off = sg * c[L] * c[SIN_F] if flip else 0.0
        return FLIP, s, sg, x - off, 0.0
    if target == SLIP:
        return SLIP, (1.0 if P > 0.0 else -1.0), sg, xE, 0.0
    if abs(P) <= c[MU_S] * N:
        return STICK, s, sg, xE, 0.0
    return SLIP, (1.0 if P > 0.0 else -1.0), sg, xE, 0.0


# -- drives (wiper_model.drive) ----------------------------------------------------------------
@_jit
def _kin(dp, th, w):
    """LinkageDrive._kin."""
    a = dp[DP_A]
    d = dp[DP_D]
    b2 = dp[DP_B2]
    c2 = dp[DP_C2]
    cmb = dp[DP_CMB]
    r0x = dp[DP_R0X]
    r0y = dp[DP_R0Y]
    k = dp[DP_K]
    ax = a * math.cos(th)
    ay = a * math.sin(th)
    u = ax - d
    e2 = u * u + ay * ay
    e = math.sqrt(e2)
    p = (cmb + e2) / (2.0 * e)
    q = c2 - p * p
    h = math.sqrt(0.0 if 0.0 > q else q)
    r4x = (p * u + h * ay) / e
    r4y = (p * ay - h * u) / e
    abx = r4x - u
    aby = r4y - ay
    cr = abx * r4y - aby * r4x
    w4 = w * (abx * ay - aby * ax) / cr
    w3 = w * (r4x * ay - r4y * ax) / cr
    al4 = (w * w * (abx * ax + aby * ay) + b2 * w3 * w3 - w4 * w4 * (abx * r4x + aby * r4y)) / cr
    return k * math.atan2(r0x * r4y - r0y * r4x, r0x * r4x + r0y * r4y), k * w4, k * al4


@_jit
def _drive_at(kind, dp, ds, t):
    """``drv.at(t)`` of the ramp, S-curve or linkage drive (state ``ds``)."""
    if kind == LINKAGE:
        return _kin(dp, ds[1] + ds[2] * (t - ds[0]), ds[2])
    T = dp[DP_T_REV]
    x = ds[1] + ds[2] * (t - ds[0])
    v = ds[2]
    a = 0.0
    n = int(ds[5])
    if kind == RAMP:
        T_in = T * (1.0 - RAMP_EDGE)
        for j in range(n):
            ti = ds[6 + 2 * j]
            d = ds[7 + 2 * j]
            tau = t - ti
            if tau < 0.0:
                continue
            if tau < T_in:
                r = d * tau / T
                a += d / T
                v += r
                x += 0.5 * r * tau
            else:
                v += d
                x += d * (tau - 0.5 * T)
        return x, v, a
    h = 0.5 * T
    for j in range(n):
        ti = ds[6 + 2 * j]
        d = ds[7 + 2 * j]
        tau = t - ti
        if tau <= 0.0:
            continue
        if tau < h:
            q = d * tau / (T * T)
            a += 4.0 * q
            v += 2.0 * q * tau
            x += (2.0 / 3.0) * q * tau * tau
        elif tau < T:
            u = T - tau
            q = d * u / (T * T)
            a += 4.0 * q
            v += d - 2.0 * q * u
            x += d * (tau - h) + (2.0 / 3.0) * q * u * u
        else:
            v += d
            x += d * (tau - h)
    return x, v, a


@_jit
def _fold(dp, ds, t):
    """_ChangeFilter._fold: changes finished by ``t`` folded into ``(t_ref, x_ref, v_f)``."""
    n = int(ds[5])
    T = dp[DP_T_REV]
    if n == 0 or t - ds[6] < T:
        return
    x = ds[1] + ds[2] * (t - ds[0])
    v = ds[2]
    m = 0
    for j in range(n):
        ti = ds[6 + 2 * j]
        d = ds[7 + 2 * j]
        if t - ti >= T:
            x += d * (t - ti - 0.5 * T)
            v += d
        else:
            ds[6 + 2 * m] = ti
            ds[7 + 2 * m] = d
            m += 1
    ds[0] = t
    ds[1] = x
    ds[2] = v
    ds[5] = float(m)


@_jit
def _drive_begin(kind, dp, ds, t, v_cmd):
    """``drv.begin(t, v_cmd)``; False when the compiled drive's change list is full."""
    if kind == LINKAGE:
        ds[1] = (ds[1] + ds[2] * (t - ds[0])) % TWO_PI
        ds[0] = t
        ds[4] = t
        ds[3] = v_cmd
        ds[2] = dp[DP_WPV] * abs(v_cmd)
        return True
    _fold(dp, ds, t)
    ds[4] = t
    d = v_cmd - ds[3]
    if d != 0.0:
        n = int(ds[5])
        if n >= MAX_ACTIVE:
            return False
        ds[6 + 2 * n] = t
        ds[7 + 2 * n] = d
        ds[5] = float(n + 1)
        ds[3] = v_cmd
    return True


@_jit
def _drive_end(kind, dp, ds, t):
    if kind == LINKAGE:
        ds[1] = (ds[1] + ds[2] * (t - ds[0])) % TWO_PI
        ds[0] = t
    else:
        _fold(dp, ds, t)


# -- the integrator (wiper_model.stepper) ------------------------------------------------------
@_jit
def _base(c, kind, dp, ds, v_cmd, xB, vB, aB, h, t1):
    if kind >= RAMP:
        return _drive_at(kind, dp, ds, t1)
    if c[SERVO] != 0.0:
        w = c[W_DRIVE]
        j0 = w * w * (v_cmd - vB) - 2.0 * c[ZETA_DRIVE] * w * aB
        vb1 = vB + h * aB + 0.5 * h * h * j0
        j1 = w * w * (v_cmd - vb1) - 2.0 * c[ZETA_DRIVE] * w * (aB + h * j0)
        return (xB + h * vB + 0.5 * h * h * aB, vB + h * aB + 0.5 * h * h * j0, aB + 0.5 * h * (j0 + j1))
    return xB + h * v_cmd, v_cmd, 0.0


@_jit
def _advance(c, kind, dp, ds, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, h, v_cmd, t1):
    """stepper._advance: ``(x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE, N, P, Nc, vxp, vyp, vEp)``
    after ``h``; the last three are the predicted velocities the forces (and powers) are evaluated at."""
    h2 = 0.5 * h * h
    x1 = x + h * vx + h2 * ax
    y1 = y + h * vy + h2 * ay
    held = mode == STICK or mode == FLIP
    if held:
        xE1 = xE
        vEp = 0.0
    else:
        xE1 = xE + h * vE + h2 * aE
        vEp = vE + h * aE
    xB1, vB1, aB1 = _base(c, kind, dp, ds, v_cmd, xB, vB, aB, h, t1)
    vxp = vx + h * ax
    vyp = vy + h * ay
    ax1, ay1, aE1, N1, P1, Nc1 = _forces(c, mode, s, sg, x1, vxp, y1, vyp, xE1, vEp, xB1, vB1)
    vE1 = 0.0 if held else vE + 0.5 * h * (aE + aE1)
    return (x1, vx + 0.5 * h * (ax + ax1), y1, vy + 0.5 * h * (ay + ay1), xE1, vE1, xB1, vB1, aB1,
            ax1, ay1, aE1, N1, P1, Nc1, vxp, vyp, vEp)


@_jit
def _locate(c, kind, dp, ds, mode, s, sg, st, h, v_cmd, t0, g0, g1, which, event_tol):
    """stepper._locate: the fraction of the substep where margin ``which`` crosses zero."""
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
    lo = 0.0
    hi = 1.0
    glo = g0
    ghi = g1
    side = 0
    tol = event_tol / h
    a0 = abs(g0)
    a1 = abs(g1)
    gtol = 1e-13 * (a1 if a1 > a0 else a0)
    for _ in range(80):
        if hi - lo <= tol or (-gtol <= ghi and ghi <= 0.0 and side == -1):
            break
        th = (lo * ghi - hi * glo) / (ghi - glo) if ghi != glo else 0.5 * (lo + hi)
        if not (lo < th and th < hi):
            th = 0.5 * (lo + hi)
        r = _advance(c, kind, dp, ds, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE,
                     th * h, v_cmd, t0 + th * h)
        g = _margin(c, mode, s, sg, r[0], r[5], r[12], r[13], r[14], r[4], which)
        if g <= 0.0:
            hi = th
            ghi = g
            if side == -1:
                glo *= 0.5
            side = -1
        else:
            lo = th
            glo = g
            if side == 1:
                ghi *= 0.5
            side = 1
    return hi


@_jit
def _substep_generic(c, kind, dp, ds, st, mode, s, sg, N, P, Nc, t, h, v_cmd, pin0, pd0,
                     acc, cnt, max_events, event_tol):
    """stepper._substep_generic.  ``acc`` = [e_in, e_diss, e_release, t_first_jump] and
    ``cnt`` = [n_slip, n_jump] are updated in place.  Returns ``(ok, st, mode, s, sg, N, P, Nc, t,
    pin, pd)`` (``ok`` False: more than ``max_events`` switches; ``t`` where it stopped; ``pin, pd``
    the powers at the end, stepper._pw)."""
    remaining = h
    for _ in range(max_events):
        x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
        r1 = _advance(c, kind, dp, ds, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE,
                      remaining, v_cmd, t + remaining)
        N1, P1, Nc1 = r1[12], r1[13], r1[14]
        best_th = 2.0
        best_k = -1
        for k in range(_n_margins(c, mode)):
            g = _margin(c, mode, s, sg, r1[0], r1[5], N1, P1, Nc1, r1[4], k)
            if g <= 0.0:
                g0 = _margin(c, mode, s, sg, x, vE, N, P, Nc, xE, k)
                g0 = 0.0 if 0.0 > g0 else g0
                th = _locate(c, kind, dp, ds, mode, s, sg, st, remaining, v_cmd, t, g0, g, k, event_tol)
                if best_k < 0 or th < best_th:
                    best_th = th
                    best_k = k
        if best_k < 0:
            pin1, pd1 = _powers(c, mode, s, sg, r1[0], r1[15], r1[2], r1[16], r1[4], r1[17], r1[6], r1[7], N1, P1)
            acc[0] += 0.5 * remaining * (pin0 + pin1)
            acc[1] += 0.5 * remaining * (pd0 + pd1)
            st1 = (r1[0], r1[1], r1[2], r1[3], r1[4], r1[5], r1[6], r1[7], r1[8], r1[9], r1[10], r1[11])
            return True, st1, mode, s, sg, N1, P1, Nc1, t, pin1, pd1
        hh = best_th * remaining
        re = _advance(c, kind, dp, ds, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE,
                      hh, v_cmd, t + hh)
        N, P, Nc = re[12], re[13], re[14]
        pin1, pd1 = _powers(c, mode, s, sg, re[0], re[15], re[2], re[16], re[4], re[17], re[6], re[7], N, P)
        acc[0] += 0.5 * hh * (pin0 + pin1)
        acc[1] += 0.5 * hh * (pd0 + pd1)
        t += hh
        # stepper._switch
        x, vx, y, vy, xE, vE, xB, vB, aB = re[0], re[1], re[2], re[3], re[4], re[5], re[6], re[7], re[8]
        e_before = _stored(c, mode, sg, x, vx, y, vy, xE, vE, xB)
        mode1, s1, sg1, xE1, vE1 = _switch_mode(c, mode, s, sg, best_k, x, vx, xE, vE, N, P)
        if mode1 == FLIGHT and mode != FLIGHT:
            cnt[1] += 1
            if cnt[1] == 1:
                acc[3] = t
        elif mode1 == SLIP and mode == STICK:
            cnt[0] += 1
        ax1, ay1, aE1, N, P, Nc = _forces(c, mode1, s1, sg1, x, vx, y, vy, xE1, vE1, xB, vB)
        mode, s, sg = mode1, s1, sg1
        st = (x, vx, y, vy, xE1, vE1, xB, vB, aB, ax1, ay1, aE1)
        release = e_before - _stored(c, mode, sg, x, vx, y, vy, xE1, vE1, xB)
        acc[2] += release
        acc[1] += release
        pin0, pd0 = _powers(c, mode, s, sg, x, vx, y, vy, xE1, vE1, xB, vB, N, P)
        remaining -= hh
        if remaining <= event_tol:
            return True, st, mode, s, sg, N, P, Nc, t, pin0, pd0
    return False, st, mode, s, sg, N, P, Nc, t, pin0, pd0


@_jit
def _square(t, v0, stroke):
    """wiper_model.drive.square_command."""
    k = math.floor(t / stroke + 1e-9)
    return v0 if k % 2 == 0 else -v0


@_jit
def _signal(code, c, st, mode, sg, N, P, n_slip, n_jump, axp, ayp, e_in, e_diss, u, y_cmd):
    """One output of WiperStepper.outputs() (OUTPUT_SPECS order), or the command."""
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
    if code == 0:
        return x
    if code == 1:
        return y
    if code == 2:
        return vx
    if code == 3:
        return vy
    if code == 4:
        return ax
    if code == 5:
        return ay
    if code == 6:
        return P * c[L] / c[K_A]
    if code == 7:
        return P / c[K_C]
    if code == 8:
        return x + (y - c[THETA_G] * x) * c[TAN_H] - xB
    if code == 9:
        return N
    if code == 10:
        return P
    if code == 11:
        return float(mode)
    if code == 12:
        return xE
    if code == 13:
        return float(n_slip)
    if code == 14:
        return float(n_jump)
    if code == 15:
        return xB
    if code == 16:
        return vB
    if code == 17:
        return aB
    if code == 18:
        return axp
    if code == 19:
        return ayp
    if code == 20:
        return vE
    if code == 21:
        if mode == FLIP:
            r = (x - xE) / c[L]
            m = r if r < 1.0 else 1.0
            return math.asin(m if m > -1.0 else -1.0)
        return sg * math.asin(c[SIN_F]) if c[FLIP_ON] != 0.0 else 0.0
    if code == 22:
        return _stored(c, mode, sg, x, vx, y, vy, xE, vE, xB)
    if code == 23:
        return e_in
    if code == 24:
        return e_diss
    if code == SIG_U:
        return u
    return y_cmd


@_jit
def run_one(c, kind, dp, ds, h, nsub, n_steps, dt, v0, stroke, tap_n, tap_c, st0, sf0, mode0,
            codes, every, rec, rf, ri, max_events, event_tol):
    """One run of ``n_steps`` steps of ``dt`` from the stepper state (``st0``: the 12 floats,
    ``sf0`` = [s, sg, N, P, Nc, ax_peak, ay_peak, e0], ``mode0``).  Writes ``rf``, ``ri`` and, for
    ``codes`` not empty, ``rec[j, :]`` at rows 0, every, 2*every, ... (row 0: initial outputs).
    ``max_events`` and ``event_tol`` are the stepper's MAX_EVENTS_PER_SUBSTEP and EVENT_TOL_S, passed
    at run time so a cached kernel never holds a stale copy."""
    x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st0
    mode = mode0
    s = sf0[0]
    sg = sf0[1]
    N = sf0[2]
    P = sf0[3]
    Nc = sf0[4]
    axp = sf0[5]
    ayp = sf0[6]
    e0 = sf0[7]
    acc = np.zeros(4)   # e_in, e_diss, e_release, t_first_jump
    acc[3] = np.nan
    cnt = np.zeros(2, dtype=np.int64)  # n_slip, n_jump
    status = ST_OK
    err_t = np.nan
    servo = c[SERVO] != 0.0
    has_drv = kind >= RAMP
    n_sig = codes.shape[0]
    n_taps = tap_n.shape[0]
    # locals of the hot loop (stepper.step)
    m_x = c[M_X]
    m_y = c[M_Y]
    k_x = c[K_X]
    c_x = c[C_X]
    k_t = c[K_T]
    k_n = c[K_N]
    c_n = c[C_N]
    k_y = c[K_Y]
    c_y = c[C_Y]
    th = c[TAN_H]
    tg = c[THETA_G]
    F_x0 = c[F_X0]
    F_y0 = c[F_Y0]
    mu_s = c[MU_S]
    N_lo = c[N_LO]
    N_hi = c[N_HI]
    m_l = c[M_L]
    c_t = c[C_T]
    flip = c[FLIP_ON] != 0.0
    tan_f = c[TAN_F]
    mu_k = c[MU_K]
    dmu = c[MU_0] - c[MU_K]
    ivs = c[INV_V_S]
    stribeck = c[STRIBECK] != 0.0
    l_lip = c[L]
    sin_f = c[SIN_F]
    cos_f = c[COS_F]
    w = c[W_DRIVE]
    w2 = w * w
    zw2 = 2.0 * c[ZETA_DRIVE] * w
    n = nsub
    h2 = 0.5 * h * h
    hh = 0.5 * h
    if n_sig > 0:
        st = (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE)
        for j in range(n_sig):
            rec[0, j] = _signal(codes[j], c, st, mode, sg, N, P, cnt[0], cnt[1], axp, ayp, acc[0], acc[1], 0.0, 0.0)
    t = 0.0
    tnow = 0.0
    # the powers the energy accounts carry into the next substep (stepper._pw, from its reset)
    pin0, pd0 = _powers(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, N, P)
    for kstep in range(n_steps):
        t = kstep * dt
        # the command: square_command(k dt) through the shaper's taps (StreamingShaper.process)
        u = _square(t, v0, stroke)
        if n_taps > 0:
            a_sh = 0.0
            for j in range(n_taps):
                kk = kstep - tap_n[j]
                uk = _square(kk * dt, v0, stroke) if kk >= 0 else 0.0
                a_sh += tap_c[j] * (uk - u)
            v_cmd = u + a_sh
        else:
            v_cmd = u
        # WiperStepper.step(t, dt, v_cmd)
        if has_drv:
            if not _drive_begin(kind, dp, ds, t, v_cmd):
                status = ST_CAPACITY
                err_t = t
                break
        elif not servo and vB != v_cmd:
            ax, ay, aE, N, P, Nc = _forces(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, v_cmd)
            vB = v_cmd
            aB = 0.0
            pin0, pd0 = _powers(c, mode, s, sg, x, vx, y, vy, xE, vE, xB, vB, N, P)
        e_in = acc[0]
        e_diss = acc[1]
        i = 0
        while i < n:
            s_ = s
            off = sg * c[L] * c[SIN_F] if flip else 0.0
            held = mode == STICK or mode == FLIP
            switched = False
            pin_a = pin0
            pd_a = pd0
            sum_in = 0.0
            sum_d = 0.0
            while i < n:
                x1 = x + h * vx + h2 * ax
                y1 = y + h * vy + h2 * ay
                if has_drv:
                    xB1, vB1, aB1 = _drive_at(kind, dp, ds, t + i * h + h)
                elif servo:
                    j0 = w2 * (v_cmd - vB) - zw2 * aB
                    xB1 = xB + h * vB + h2 * aB
                    vB1 = vB + h * aB + h2 * j0
                    aB1 = aB + hh * (j0 + (w2 * (v_cmd - vB1) - zw2 * (aB + h * j0)))
                else:
                    xB1 = xB + h * v_cmd
                    vB1 = v_cmd
                    aB1 = 0.0
                vxp = vx + h * ax
                vyp = vy + h * ay
                if held:
                    xE1 = xE
                    vEp = 0.0
                else:
                    xE1 = xE + h * vE + h2 * aE
                    vEp = vE + h * aE
                u_ = y1 - tg * x1
                du = vyp - tg * vxp
                tphi = 0.0
                dflip = 0.0
                ddf = 0.0
                if mode == FLIP:
                    sphi = (x1 - xE1) / l_lip
                    cphi = math.sqrt(_pymax0(1.0 - sphi * sphi))
                    tphi = sphi / cphi
                    dflip = -u_ + l_lip * (cphi - cos_f)
                    Ns = k_n * dflip
                    ddf = -du - tphi * vxp
                    Nr = Ns + c_n * ddf
                    N1 = 0.0 if dflip <= 0.0 or Nr < 0.0 else Nr
                else:
                    Ns = k_n * -u_
                    Nr = Ns + c_n * -du
                    N1 = 0.0 if mode == FLIGHT or u_ >= 0.0 or Nr < 0.0 else Nr
                Nc1 = Nr if Nr < Ns else Ns
                de = vxp + du * th - vB1
                Fa = k_x * (x1 + u_ * th - xB1) + c_x * de
                dv = vxp - vEp
                mu = mu_k
                if mode == FLIP:
                    P1 = -N1 * tphi
                else:
                    P1 = k_t * (x1 - off - xE1) + c_t * dv
                if held:
                    aE1 = 0.0
                elif mode == SLIP:
                    if stribeck:
                        r = vEp * ivs
                        mu = mu_k + dmu * math.exp(-r * r)
                    aE1 = (P1 - s_ * mu * N1) / m_l
                else:
                    aE1 = P1 / m_l
                fy = -Fa * th - k_y * u_ - c_y * vyp - F_y0 + N1
                ax1 = (-Fa - F_x0 - P1 + tg * (th * Fa + k_y * u_ - N1)) / m_x
                ay1 = fy / m_y
                vx1 = vx + hh * (ax + ax1)
                vE1 = 0.0 if held else vE + hh * (aE + aE1)
                if mode == STICK:
                    ok = Nc1 - N_lo > 0.0 and mu_s * N1 - abs(P1) > 0.0 and (not flip or sg * P1 + N1 * tan_f > 0.0)
                elif mode == SLIP:
                    ok = Nc1 - N_lo > 0.0 and s_ * vE1 > 0.0
                elif mode == FLIP:
                    rr = sg * (x1 - xE1) / l_lip
                    ok = Nc1 - N_lo > 0.0 and rr + sin_f > 0.0 and sin_f - rr > 0.0
                else:
                    ok = N_hi - Nc1 > 0.0
                if not ok:
                    switched = True
                    break
                vy1 = vy + hh * (ay + ay1)
                # the powers where the forces were evaluated (the predicted state)
                pin1 = -Fa * vB1 - F_x0 * vxp - F_y0 * vyp
                pd1 = c_x * de * de + c_y * vyp * vyp
                if mode == FLIP:
                    if dflip > 0.0:
                        pd1 += (N1 - Ns) * ddf
                else:
                    if mode != FLIGHT and u_ < 0.0:
                        pd1 -= (N1 - Ns) * du
                    pd1 += c_t * dv * dv
                if mode == SLIP:
                    pd1 += mu * N1 * abs(vEp)
                sum_in += pin1
                sum_d += pd1
                pin0 = pin1
                pd0 = pd1
                x = x1
                vx = vx1
                y = y1
                vy = vy1
                xE = xE1
                vE = vE1
                xB = xB1
                vB = vB1
                aB = aB1
                ax = ax1
                ay = ay1
                aE = aE1
                N = N1
                P = P1
                Nc = Nc1
                if ax1 > axp or -ax1 > axp:
                    axp = abs(ax1)
                if ay1 > ayp or -ay1 > ayp:
                    ayp = abs(ay1)
                i += 1
            e_in += h * sum_in + hh * (pin_a - pin0)
            e_diss += h * sum_d + hh * (pd_a - pd0)
            if not switched:
                break
            # a substep with a switch: the generic path
            acc[0] = e_in
            acc[1] = e_diss
            ok2, st, mode, s, sg, N, P, Nc, tnow, pin0, pd0 = _substep_generic(
                c, kind, dp, ds, (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE), mode, s, sg, N, P, Nc,
                t + i * h, h, v_cmd, pin0, pd0, acc, cnt, max_events, event_tol)
            x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE = st
            if not ok2:
                status = ST_EVENTS
                err_t = tnow
                break
            e_in = acc[0]
            e_diss = acc[1]
            if abs(ax) > axp:
                axp = abs(ax)
            if abs(ay) > ayp:
                ayp = abs(ay)
            i += 1
        if status != ST_OK:
            break
        acc[0] = e_in
        acc[1] = e_diss
        if has_drv:
            _drive_end(kind, dp, ds, t + dt)
        tnow = t + dt
        if n_sig > 0 and (kstep + 1) % every == 0:
            row = (kstep + 1) // every
            st = (x, vx, y, vy, xE, vE, xB, vB, aB, ax, ay, aE)
            for j in range(n_sig):
                rec[row, j] = _signal(codes[j], c, st, mode, sg, N, P, cnt[0], cnt[1], axp, ayp,
                                      acc[0], acc[1], u, v_cmd)
    rf[R_AXP] = axp
    rf[R_AYP] = ayp
    rf[R_TFJ] = acc[3]
    rf[R_X] = x
    rf[R_VX] = vx
    rf[R_Y] = y
    rf[R_VY] = vy
    rf[R_XE] = xE
    rf[R_VE] = vE
    rf[R_XB] = xB
    rf[R_VB] = vB
    rf[R_AB] = aB
    rf[R_AX] = ax
    rf[R_AY] = ay
    rf[R_AE] = aE
    rf[R_S] = s
    rf[R_SG] = sg
    rf[R_N] = N
    rf[R_P] = P
    rf[R_NC] = Nc
    rf[R_EIN] = acc[0]
    rf[R_EDISS] = acc[1]
    rf[R_EREL] = acc[2]
    rf[R_E0] = e0
    rf[R_T] = tnow
    rf[R_ERR_T] = err_t
    rf[R_ERR_H] = h
    rf[R_PIN] = pin0
    rf[R_PD] = pd0
    ri[I_STATUS] = status
    ri[I_MODE] = mode
    ri[I_NSLIP] = cnt[0]
    ri[I_NJUMP] = cnt[1]


@_jit
def run_batch(coef, kind, dp, ds, h, nsub, n_steps, dt, v0, stroke, tap_start, tap_n, tap_c, st0, sf0,
              mode0, codes, every, rec, rf, ri, max_events, event_tol):
    """Every run ``r`` of the batch, in turn (the GIL released: the engine runs batches on threads;
    runs share nothing but read-only inputs).  ``tap_start`` holds ``len(coef) + 1`` offsets into
    ``tap_n`` / ``tap_c``."""
    for r in range(coef.shape[0]):
        a, b = tap_start[r], tap_start[r + 1]
        run_one(coef[r], kind[r], dp[r], ds[r], h[r], nsub[r], n_steps, dt, v0[r], stroke[r],
                tap_n[a:b], tap_c[a:b], (st0[r, 0], st0[r, 1], st0[r, 2], st0[r, 3], st0[r, 4], st0[r, 5],
                                         st0[r, 6], st0[r, 7], st0[r, 8], st0[r, 9], st0[r, 10], st0[r, 11]),
                sf0[r], mode0[r], codes, every, rec[r], rf[r], ri[r], max_events, event_tol)
