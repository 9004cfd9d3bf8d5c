"""Physical parameters of the 2D arm/blade wiper model (MODEL.md).

Every parameter is SI unless its name says otherwise (``*_deg``, ``*_hz``).
``PARAMETER_SPECS`` carries, for each field, the structured name used by the FMU
and the CSV files, the unit, the allowed range, a description and its provenance
(``paper``, ``chosen`` or ``tuned``).  The tuned stiffnesses ``k_x`` and ``k_n``
are not inputs: they are solved from the target stick-mode eigenfrequencies
``f_stick_x_hz`` and ``f_stick_y_hz`` (see :func:`solve_stick_stiffness`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

__all__ = [
    "ParameterError",
    "ParamSpec",
    "PARAMETER_SPECS",
    "WiperParameters",
    "solve_stick_stiffness",
    "solve_stick_stiffness_neck",
    "DRIVE_MODELS",
    "LIP_MODELS",
    "CALIBRATED_FIT",
    "OMEGA_H_MAX",
]

DRIVE_MODELS = ("ideal", "ramp", "scurve", "servo", "linkage")

#: notes(): the largest static lip deflection, as a fraction of the lip's length l, the linear
#: lip springs are taken to hold for; the largest glass slope of the small-slope contact forms.
LIP_DEFLECTION_MAX = 0.5
GLASS_SLOPE_MAX = 0.1
LIP_MODELS = ("flip", "fixed", "rigid_flip")

#: Provenance of the defaults taken from the calibration (PARAMETER_SPECS' sources).
_CAL = "calibrated: the fit to Table 2 (docs/model.md, 'Defaults from the calibration')"

#: The calibration's fit to the paper's Table 2 (docs/model.md, "Defaults from the calibration"),
#: by structured name: the provenance of the defaults that differ from v2's choices. Reproduced by
#: ``wiper-cosim calibrate --target paper --set drive.model=ramp --set blade.lip_model=fixed --free
#: drive.t_rev,contact.mu_s,contact.stribeck_ratio,contact.v_s,arm.zeta_x,contact.zeta_n,blade.zeta_lip,contact.angle
#: --screen 64`` from the v2 defaults (contact.angle fitted 16.11: the paper's 16 kept; the others to 3 digits). The defaults of
#: :class:`WiperParameters` are this fit (a test keeps them equal).
CALIBRATED_FIT = {"drive.model": "ramp", "drive.t_rev": 0.267, "blade.lip_model": "fixed", "contact.mu_s": 0.329,
                  "contact.stribeck_ratio": 0.329 / 0.30, "contact.v_s": 0.0109, "arm.zeta_x": 0.0274,
                  "contact.zeta_n": 0.0122, "blade.zeta_lip": 0.477}


class ParameterError(ValueError):
    """A model parameter is out of its allowed range (names parameter, value and range)."""


@dataclass(frozen=True)
class ParamSpec:
    """Metadata of one parameter: structured name, unit, range and provenance."""

    field: str
    name: str  # structured FMU / CSV name
    unit: str
    lo: float | None
    hi: float | None
    lo_open: bool
    hi_open: bool
    description: str
    source: str

    def range_text(self) -> str:
        # The project's wording of an interval; copies: shaper._validate.interval_text (the
        # scenario schema uses that one) and fmu_src._fmu_common.Var.range_text, which cannot
        # import a core. tests/test_validation_wording.py keeps the three equal.
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"{'<' if self.hi_open else '<='} {self.hi:g}")
        return "a finite number" + (" " + " and ".join(parts) if parts else "")

    def check(self, value) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(
                f"{self.field} ({self.name}) = {value!r} is not allowed: must be {self.range_text()}"
            )
        v = float(value)
        ok = math.isfinite(v)
        if ok and self.lo is not None:
            ok = v > self.lo if self.lo_open else v >= self.lo
        if ok and self.hi is not None:
            ok = v < self.hi if self.hi_open else v <= self.hi
        if not ok:
            raise ParameterError(
                f"{self.field} ({self.name}) = {v!r} is not allowed: must be {self.range_text()}"
            )


def _spec(field, name, unit, lo, hi, description, source, lo_open=False, hi_open=False):
    return ParamSpec(field, name, unit, lo, hi, lo_open, hi_open, description, source)


#: One entry per numeric field of :class:`WiperParameters`, in field order.
PARAMETER_SPECS: tuple[ParamSpec, ...] = (
    # Ranges are the physically meaningful ones for a passenger-car wiper (docs/model.md,
    # "Parameter ranges"), inclusive at both ends, so a value an FMU host may declare is never
    # refused for being on a bound.
    _spec("F0", "arm.F0", "N", 0.1, 100.0, "arm pressure (normal arm load)", "paper: 8.3 N, study 1.3-10.5 N"),
    _spec("mu_k", "contact.mu", "1", 0.01, 1.5, "kinetic friction coefficient of the rubber lip", "paper: 0.30, study 0.11-0.56"),
    _spec("mu_s", "contact.mu_s", "1", 0.01, 2.0, "static (breakaway) friction coefficient, >= mu_0 = stribeck_ratio mu_k", f"{_CAL}: 0.329"),
    _spec("stribeck_ratio", "contact.stribeck_ratio", "1", 1.0, 3.0, "mu_0/mu_k: friction at zero slip speed over kinetic friction; mu_0 = mu_s makes the break-away continuous, 1 keeps a force step mu_s -> mu_k", f"{_CAL}: mu_s/mu_k = 0.329/0.30 (mu_0 = mu_s: no force step at break-away)"),
    _spec("v_s", "contact.v_s", "m/s", 1e-4, 1.0, "Stribeck velocity", f"{_CAL}: 0.0109 m/s"),
    _spec("theta_F_deg", "contact.angle", "deg", 1.0, 40.0, "contact angle theta_F: the lip's lean from the glass normal when it lies on its stop (sets the flip geometry and the preloads)", "paper: 16 deg, study 9-18.5 deg"),
    _spec("theta_H_deg", "arm.theta_H", "deg", 1.0, 40.0, "arm head twist angle theta_H", "chosen: 10 deg"),
    _spec("theta_G", "contact.theta_G", "1", -0.5, 0.5, "windshield slope dy/dx along the wiping direction (0 = flat glass)", "chosen: 0"),
    _spec("m_x", "arm.m_x", "kg", 0.01, 5.0, "effective mass in the wiping direction", "chosen: 0.20 kg"),
    _spec("m_y", "arm.m_y", "kg", 0.01, 5.0, "effective mass normal to the glass", "chosen: 0.20 kg"),
    _spec("m_lip", "blade.m_lip", "kg", 1e-4, 0.05, "effective mass of the sliding lip tip (its own equation in slip and flight)", "chosen: 1 g (lip tip of a 0.5 m blade)"),
    # an undamped lip tip (zeta_lip = 0) would ring for ever while it slides: rubber is lossy
    _spec("zeta_lip", "blade.zeta_lip", "1", 0.01, 2.0, "damping ratio of the lip tip on its tangential stiffness, c_t = 2 zeta_lip sqrt(k_t m_lip)", f"{_CAL}: 0.477"),
    _spec("l_a", "blade.l_a", "m", 1e-4, 0.02, "rubber head length l_a", "chosen: 2 mm"),
    _spec("l_b", "blade.l_b", "m", 1e-4, 0.02, "rubber neck length l_b", "chosen: 2 mm"),
    _spec("l_c", "blade.l_c", "m", 1e-4, 0.02, "rubber lip length l_c", "chosen: 5 mm"),
    _spec("k_c", "blade.k_c", "N/m", 100.0, 1e6, "lip bending stiffness k_c", "chosen: 1.0e4 N/m"),
    _spec("kappa", "blade.kappa", "1", 0.01, 100.0, "stiffness ratio kappa = l^2 k_c / k_a", "chosen: 1"),
    _spec("f_stick_x_hz", "arm.f_stick_x", "Hz", 10.0, 500.0, "target undamped stick-mode eigenfrequency, x-dominant mode (sets k_x)", "paper: 92.72 Hz"),
    _spec("f_stick_y_hz", "arm.f_stick_y", "Hz", 10.0, 500.0, "target undamped stick-mode eigenfrequency, y-dominant mode (sets k_n)", "paper: 128.2 Hz"),
    _spec("zeta_x", "arm.zeta_x", "1", 0.0, 0.9, "damping ratio of the arm spring, c_x = 2 zeta_x sqrt(k_x m_x)", f"{_CAL}: 2.74 %"),
    _spec("zeta_n", "contact.zeta_n", "1", 0.0, 0.9, "damping ratio of the normal contact, c_n = 2 zeta_n sqrt(k_n m_y)", f"{_CAL}: 1.22 %"),
    _spec("k_y", "arm.k_y", "N/m", 0.0, 1e6, "arm spring normal to the glass", "chosen: 0"),
    _spec("c_y", "arm.c_y", "N.s/m", 0.0, 1e3, "arm damper normal to the glass", "chosen: 0"),
    _spec("f_drive_hz", "drive.f_hz", "Hz", 0.1, 100.0, "bandwidth (natural frequency) of the drive's velocity servo (drive.model = 'servo')", "tuned: 2.5 Hz, see docs"),
    _spec("zeta_drive", "drive.zeta", "1", 0.1, 10.0, "damping ratio of the drive's velocity servo (drive.model = 'servo')", "chosen: 1 (critically damped)"),
    _spec("t_rev_s", "drive.t_rev", "s", 1e-3, 2.0, "reversal time of the 'ramp' and 'scurve' drives: a command change is spread over exactly t_rev", f"{_CAL}: 0.267 s (the default drive is the ramp); mapped from 2 ms to 0.5 s"),
    # the 'linkage' drive: a motor crank driving the wiper pivot through a crank-rocker four-bar
    _spec("crank_m", "drive.crank", "m", 0.005, 0.5, "linkage: motor crank length (link 2)", "chosen: 40 mm (docs/drives.md)"),
    _spec("coupler_m", "drive.coupler", "m", 0.01, 2.0, "linkage: coupler / drive rod length (link 3)", "chosen: 245.97 mm, equal strokes crank^2 + ground^2 = coupler^2 + rocker^2 (docs/drives.md)"),
    _spec("rocker_m", "drive.rocker", "m", 0.005, 0.5, "linkage: rocker (pivot lever) length (link 4)", "chosen: 60 mm (docs/drives.md)"),
    _spec("ground_m", "drive.ground", "m", 0.02, 2.0, "linkage: distance from the motor shaft to the wiper pivot (link 1)", "chosen: 250 mm (docs/drives.md)"),
    _spec("arm_m", "drive.arm", "m", 0.05, 2.0, "linkage: radius from the wiper pivot to the modelled blade point (x_B = arm * rocker angle)", "chosen: 0.45 m (docs/drives.md)"),
    _spec("motor_rpm", "drive.motor_rpm", "rev/min", 1.0, 200.0, "linkage: crank speed (wipe cycles per minute) when |v_cmd| = drive.v_nom", "FMVSS 104: at least 45 cycles/min (docs/drives.md)"),
    _spec("v_nom", "drive.v_nom", "m/s", 0.01, 5.0, "linkage: command magnitude that runs the motor at drive.motor_rpm (the crank speed follows |v_cmd|)", "paper: V0 = 0.25 m/s"),
    _spec("n_lo_frac", "contact.N_lo_frac", "1", 1e-5, 0.1, "lift-off threshold N_lo as a fraction of F0", "chosen: 1e-3"),
    _spec("n_hi_frac", "contact.N_hi_frac", "1", 2e-5, 0.2, "re-contact threshold N_hi as a fraction of F0 (> N_lo_frac)", "chosen: 2e-3"),
    _spec("max_substep_s", "solver.max_substep", "s", 1e-6, 1e-3, "largest internal integration substep (the substep used is also at most 0.25 / omega_max of the current parameters)", "chosen: 1e-4 s (peaks within 1 % of the reference solver, tests/test_wiper_reference.py)"),
    # the compliant lip (blade.lip_model = 'flip'): its neck between the stops, the stops' soft
    # onset (their stiffness is the neck stiffness k_a) and their damping (docs/model.md, "The compliant lip")
    _spec("k_hinge", "blade.k_hinge", "N.m/rad", 1e-4, 1.0, "compliant lip: torsional stiffness of the rubber neck about the upright, between the stops", "chosen: 0.01 N m/rad (small against the overturning moment N l of the loaded lip, 0.075 N m/rad)"),
    _spec("stop_soft_deg", "blade.stop_soft", "deg", 0.1, 15.0, "compliant lip: the stops stiffen over this angle and are fully stiff (k_a) at +-contact.angle", "chosen: 3.2 deg (the preloaded lip then rests at contact.angle with the defaults)"),
    _spec("zeta_stop", "blade.zeta_stop", "1", 0.0, 2.0, "compliant lip: damping ratio the stop's damper gives the y stick mode at rest", "chosen: 0.1"),
)

#: The arm force (N, the paper's) under which the compliant lip's k_x and k_n are tuned to the stick frequencies.
NECK_TUNING_F0 = 8.3
#: notes(): the compliant lip's resting contact force, as a fraction of its buckling load k_c l, and
#: the distance (deg) of its rest lean from contact.angle, beyond which a note is given.
NECK_BUCKLING_FRACTION = 0.5
NECK_REST_TOL_DEG = 1.0
#: notes(): the relative distance of the compliant lip's stick modes from their targets a note is given beyond
NECK_MODE_TOL = 0.01
#: ... within this factor of the fixed lip's k_x and k_n (the closest pair there where the targets are out of reach)
NECK_TUNING_SPAN = 4.0

#: Largest ``omega_max * h`` of the explicit substep: 25 substeps per period of the fastest mode
#: (velocity-Verlet phase error (omega h)^2/24 = 0.26 % per period; stable below 2).
OMEGA_H_MAX = 0.25

_SPEC_BY_FIELD = {s.field: s for s in PARAMETER_SPECS}


def solve_stick_stiffness(m_x, m_y, k_t, k_y, tan_h, f_x_hz, f_y_hz):
    """Solve ``k_x`` and ``k_n`` so the STICK stiffness matrix has the target eigenfrequencies.

    ``K = [[k_x + k_t, k_x t], [k_x t, k_x t^2 + k_n + k_y]]``, ``M = diag(m_x, m_y)``,
    ``t = tan(theta_H)``.  Trace and determinant of ``M^-1 K`` give a quadratic in
    ``a = k_x + k_t``; the root whose x-direction frequency ``sqrt(a/m_x)`` is
    nearer the x target is taken (the x-dominant mode is the ``f_x_hz`` one).
    Raises :class:`ParameterError` when no positive ``k_x``, ``k_n`` exist.
    """
    lx = (2 * math.pi * f_x_hz) ** 2
    ly = (2 * math.pi * f_y_hz) ** 2
    s, p = lx + ly, lx * ly
    t2 = tan_h * tan_h
    # a*m_y*s - m_y*a^2/m_x - (a-k_t)^2 t2 = p*m_x*m_y
    qa = -(m_y / m_x) - t2
    qb = m_y * s + 2 * k_t * t2
    qc = -k_t * k_t * t2 - p * m_x * m_y
    disc = qb * qb - 4 * qa * qc
    candidates = []
    normal = []  # the normal stiffness k_n + k_y each root with k_x > 0 needs
    if disc >= 0:
        for sign in (1.0, -1.0):
            a = (-qb + sign * math.sqrt(disc)) / (2 * qa)
            k_x = a - k_t
            k_n = m_y * (s - a / m_x) - k_x * t2 - k_y
            if k_x > 0:
                normal.append(k_n + k_y)
            if k_x > 0 and k_n > 0:
                candidates.append((abs(a / m_x - lx), k_x, k_n))
    if not candidates and k_y > 0 and normal and max(normal) > 0:
        raise ParameterError(
            f"k_y (arm.k_y) = {k_y!r} is not allowed with f_stick_x_hz = {f_x_hz!r}, f_stick_y_hz = {f_y_hz!r}: the "
            f"stick frequencies leave the glass contact and the arm's normal spring together {max(normal):.6g} N/m, "
            f"so arm.k_y must be below that (or arm.f_stick_y higher)")
    if not candidates:
        raise ParameterError(
            f"f_stick_x_hz = {f_x_hz!r}, f_stick_y_hz = {f_y_hz!r} are not allowed: no positive "
            f"k_x, k_n give these stick eigenfrequencies with m_x = {m_x!r}, m_y = {m_y!r}, "
            f"k_t = {k_t!r} N/m (the lip alone sets {math.sqrt(k_t / m_x) / (2 * math.pi):.4g} Hz); "
            f"the arm coupling tan(theta_H) = {tan_h:.4g} needs the targets further apart (or a smaller "
            "theta_H), and both above the lip-alone frequency"
        )
    candidates.sort()
    return candidates[0][1], candidates[0][2]


def _eig_hz(m_x, m_y, K):
    """The two undamped eigenfrequencies (Hz, ascending) of ``diag(m_x, m_y)^-1 K``, ``K`` 2x2."""
    a, b, c, d = K[0][0] / m_x, K[0][1] / m_x, K[1][0] / m_y, K[1][1] / m_y
    tr, det = a + d, a * d - b * c
    disc = math.sqrt(max(tr * tr / 4.0 - det, 0.0))
    lo, hi = tr / 2.0 - disc, tr / 2.0 + disc
    return math.sqrt(max(lo, 0.0)) / (2 * math.pi), math.sqrt(max(hi, 0.0)) / (2 * math.pi)


def neck_rest(p, k_x, k_n, F_x0, F_y0):
    """The compliant lip at rest: ``(phi, N0, K_phiphi, phi_x, phi_y)`` with stiffnesses ``k_x, k_n``
    (the attitude of :func:`wiper_model.model.rest_attitude`, the torque balance's stiffness and the
    attitude's derivatives by the arm's ``x`` and ``y`` there, docs/model.md "The compliant lip")."""
    from .model import rest_lean, stop_law

    t, tg, l = math.tan(math.radians(p.theta_H_deg)), p.theta_G, p.l_a / 2 + p.l_b + p.l_c
    tf, eps = math.radians(p.theta_F_deg), math.radians(p.stop_soft_deg)
    k_s = l * l * p.k_c / p.kappa
    e = -(F_x0 + tg * F_y0) / k_x
    u, phi, g = rest_lean(p.k_hinge, k_s, eps, tf - eps, l, math.cos(tf), k_n, p.k_y, k_x * e * t + F_y0)
    N0 = k_n * (g - u)
    sp, cp = math.sin(phi), math.cos(phi)
    K = (p.k_hinge + stop_law(k_s, eps, tf - eps, phi)[1] + p.k_c * l * l * cp * cp + k_n * l * l * sp * sp
         - N0 * l * cp)
    return phi, N0, K, l * (p.k_c * cp + k_n * tg * sp) / K, -k_n * l * sp / K


def neck_stick_matrix(p, k_x, k_n, F_x0, F_y0):
    """The STICK stiffness matrix of the compliant lip at rest, the attitude condensed out:
    the fixed lip's (:mod:`wiper_model.modal`) with the bending stiffness ``k_c`` for ``k_t``,
    less ``K_phiphi phi_q phi_q^T``, ``phi_q = (phi_x, phi_y)``."""
    t, tg = math.tan(math.radians(p.theta_H_deg)), p.theta_G
    alpha = 1.0 - tg * t
    kny = k_n + p.k_y
    _, _, K, px, py = neck_rest(p, k_x, k_n, F_x0, F_y0)
    return ((k_x * alpha * alpha + p.k_c - K * px * px, k_x * alpha * t - K * px * py),
            (k_x * alpha * t - kny * tg - K * px * py, k_x * t * t + kny - K * py * py))


def solve_stick_stiffness_neck(p, F_x0, F_y0, k_x, k_n):
    """``(k_x, k_n, f_x, f_y)``: the stiffnesses that give the compliant lip's condensed STICK matrix
    (:func:`neck_stick_matrix`) the target eigenfrequencies, and the frequencies they give.

    Gauss-Newton on ``(log k_x, log k_n)`` with a finite-difference Jacobian and a step halved until
    the relative frequency error falls, from the fixed lip's values ``k_x, k_n``, to 1e-10.  Where
    the lip's lean couples the modes so that no stiffnesses within a factor NECK_TUNING_SPAN of the
    fixed lip's reach both targets, the closest pair there is returned (``notes()`` says so, with
    the frequencies it gives)."""
    target = (p.f_stick_x_hz, p.f_stick_y_hz)

    def resid(z):
        f = _eig_hz(p.m_x, p.m_y, neck_stick_matrix(p, math.exp(z[0]), math.exp(z[1]), F_x0, F_y0))
        f = f if target[0] <= target[1] else f[::-1]  # the x-dominant mode is the f_stick_x one
        return (f[0] / target[0] - 1.0, f[1] / target[1] - 1.0), f

    z = (math.log(k_x), math.log(k_n))
    span = math.log(NECK_TUNING_SPAN)
    lo, hi = (z[0] - span, z[1] - span), (z[0] + span, z[1] + span)
    r, f = resid(z)
    for _ in range(60):
        err = math.hypot(*r)
        if err < 1e-10:
            break
        h = 1e-6
        r0, r1 = resid((z[0] + h, z[1]))[0], resid((z[0], z[1] + h))[0]
        j00, j01, j10, j11 = (r0[0] - r[0]) / h, (r1[0] - r[0]) / h, (r0[1] - r[1]) / h, (r1[1] - r[1]) / h
        # the least-squares step (J^T J) dz = J^T r, a little regularised
        a, b, d = j00 * j00 + j10 * j10, j00 * j01 + j10 * j11, j01 * j01 + j11 * j11
        g0, g1 = j00 * r[0] + j10 * r[1], j01 * r[0] + j11 * r[1]
        a, d = a * (1 + 1e-12) + 1e-30, d * (1 + 1e-12) + 1e-30
        det = a * d - b * b
        dz = ((g0 * d - g1 * b) / det, (g1 * a - g0 * b) / det)
        step = min(1.0, 1.0 / max(abs(dz[0]), abs(dz[1]), 1e-300))  # at most a factor e per step
        for _ in range(30):
            zn = (min(max(z[0] - step * dz[0], lo[0]), hi[0]), min(max(z[1] - step * dz[1], lo[1]), hi[1]))
            rn, fn = resid(zn)
            if math.hypot(*rn) < err:
                z, r, f = zn, rn, fn
                break
            if step < 1e-6:
                step = 0.0
                break
            step *= 0.5
        else:
            break  # no descent: the closest pair
        if step == 0.0 or err - math.hypot(*r) < 1e-9 * err:
            break
    return math.exp(z[0]), math.exp(z[1]), f[0], f[1]


def omega_bound(p, d) -> float:
    """An upper bound (rad/s) of every rate the explicit substep must resolve.

    The largest of: the undamped natural frequencies of the arm in STICK and SLIP (Gershgorin
    bound of ``M^-1 K``, with the friction coupling ``mu_s k_n`` in SLIP), the lip tip on its
    tangential stiffness (``sqrt(k_t (1/m_lip + 1/m_x))``), the normal contact with the lip on the
    glass, the drive servo's natural frequency, and every damping rate ``c/m`` (the explicit scheme
    needs ``h c/m`` small as well).  ``d`` holds the derived stiffnesses.
    """
    t = d["tan_h"]
    tg = abs(p.theta_G)
    k_x, k_n, k_t = d["k_x"], d["k_n"], d["k_t"]
    kxx = k_x * (1.0 + tg * t) ** 2 + k_t + (k_n + p.k_y) * tg * (tg + p.mu_s)
    kxy = k_x * (1.0 + tg * t) * t + (k_n + p.k_y) * (tg + p.mu_s)
    kyy = k_x * t * t + k_n + p.k_y
    arm = max((kxx + kxy) / p.m_x, (kyy + kxy) / p.m_y)
    if p.lip_model == "flip":  # the compliant lip: its tip is at most as stiff as the bending k_c
        k_t = p.k_c
        kxx += k_t - d["k_t"]
    lip = k_t * (1.0 / p.m_lip + 1.0 / p.m_x)
    rates = (
        2 * p.zeta_x * math.sqrt(k_x * p.m_x) / p.m_x,
        2 * p.zeta_n * math.sqrt(k_n * p.m_y) / p.m_y + p.c_y / p.m_y,
        2 * p.zeta_lip * math.sqrt(k_t * p.m_lip) / p.m_lip,
        2 * math.pi * p.f_drive_hz * max(1.0, 2 * p.zeta_drive),
        d.get("c_s_rate", 0.0),
    )
    return max(math.sqrt(arm), math.sqrt(lip), *rates)


@dataclass(frozen=True)
class WiperParameters:
    """All parameters of the wiper model (SI; angles in degrees where named ``*_deg``).

    Provenance: ``F0``, ``mu_k``, ``theta_F_deg``, the stick frequencies are the paper's; the
    drive (ramp, ``t_rev_s``), the lip model (fixed), ``mu_s``, ``stribeck_ratio``, ``v_s`` and
    the damping ratios are calibrated to Table 2 (docs/model.md); the rest are chosen (MODEL.md)
    or tuned (``f_drive_hz``).  Derived quantities
    (``l``, ``k_a``, ``k_t``, ``k_x``, ``k_n``, dampers, preloads) are attributes
    computed once in ``__post_init__``.
    """

    F0: float = 8.3
    mu_k: float = 0.30
    mu_s: float = 0.329
    stribeck_ratio: float = 0.329 / 0.30
    v_s: float = 0.0109
    theta_F_deg: float = 16.0
    theta_H_deg: float = 10.0
    theta_G: float = 0.0
    m_x: float = 0.20
    m_y: float = 0.20
    m_lip: float = 1e-3
    zeta_lip: float = 0.477
    l_a: float = 2e-3
    l_b: float = 2e-3
    l_c: float = 5e-3
    k_c: float = 1.0e4
    kappa: float = 1.0
    f_stick_x_hz: float = 92.72
    f_stick_y_hz: float = 128.2
    zeta_x: float = 0.0274
    zeta_n: float = 0.0122
    k_y: float = 0.0
    c_y: float = 0.0
    f_drive_hz: float = 2.5
    zeta_drive: float = 1.0
    t_rev_s: float = 0.267
    crank_m: float = 0.040
    coupler_m: float = math.sqrt(0.040 ** 2 + 0.250 ** 2 - 0.060 ** 2)  # equal strokes
    rocker_m: float = 0.060
    ground_m: float = 0.250
    arm_m: float = 0.45
    motor_rpm: float = 45.0
    v_nom: float = 0.25
    n_lo_frac: float = 1e-3
    n_hi_frac: float = 2e-3
    max_substep_s: float = 1e-4
    k_hinge: float = 0.01
    stop_soft_deg: float = 3.2
    zeta_stop: float = 0.1
    drive_model: str = "ramp"
    lip_model: str = "fixed"

    def __post_init__(self):
        for spec in PARAMETER_SPECS:
            spec.check(getattr(self, spec.field))
        if self.drive_model not in DRIVE_MODELS:
            raise ParameterError(
                f"drive_model (drive.model) = {self.drive_model!r} is not allowed: must be one of "
                + ", ".join(repr(m) for m in DRIVE_MODELS)
            )
        if self.lip_model not in LIP_MODELS:
            raise ParameterError(
                f"lip_model (blade.lip_model) = {self.lip_model!r} is not allowed: must be one of "
                + ", ".join(repr(m) for m in LIP_MODELS)
            )
        mu_0 = self.mu_k * self.stribeck_ratio
        if not mu_0 <= self.mu_s * (1.0 + 1e-12):
            raise ParameterError(
                f"mu_s (contact.mu_s) = {self.mu_s!r} is not allowed: must be >= mu_0 = mu_k * "
                f"stribeck_ratio = {mu_0!r} (friction at zero slip speed cannot exceed static "
                f"friction): with contact.mu = {self.mu_k:g} set contact.mu_s >= {mu_0:g} too, or "
                "lower contact.stribeck_ratio"
            )
        mu_0 = min(mu_0, self.mu_s)
        if not self.n_hi_frac > self.n_lo_frac:
            raise ParameterError(
                f"n_hi_frac (contact.N_hi_frac) = {self.n_hi_frac!r} is not allowed: must be > "
                f"n_lo_frac = {self.n_lo_frac!r} (hysteresis against chattering)"
            )
        if not self.theta_F_deg + self.theta_H_deg < 90.0:
            raise ParameterError(
                f"theta_F_deg + theta_H_deg (contact.angle + arm.theta_H) = "
                f"{self.theta_F_deg + self.theta_H_deg!r} is not allowed: must be < 90 deg "
                "(the preloads divide by cos(theta_H + theta_F))"
            )
        if self.lip_model == "flip" and not self.stop_soft_deg < self.theta_F_deg:
            raise ParameterError(
                f"stop_soft_deg (blade.stop_soft) = {self.stop_soft_deg!r} is not allowed with blade.lip_model = "
                f"'flip': must be < contact.angle = {self.theta_F_deg!r} deg (the stops' soft onset begins at "
                "contact.angle - blade.stop_soft, which must lean off the upright)")
        th = math.radians(self.theta_H_deg)
        tf = math.radians(self.theta_F_deg)
        l = self.l_a / 2 + self.l_b + self.l_c
        k_a = l * l * self.k_c / self.kappa
        k_t = self.k_c / (1.0 + self.kappa)
        tan_h = math.tan(th)
        k_x, k_n = solve_stick_stiffness(
            self.m_x, self.m_y, k_t, self.k_y, tan_h, self.f_stick_x_hz, self.f_stick_y_hz
        )
        F_x0 = -math.sin(tf) / math.cos(th + tf) * self.F0
        F_y0 = math.cos(tf) / math.cos(th + tf) * self.F0
        c_s = phi_rest = c_s_rate = 0.0
        stick_hz = (self.f_stick_x_hz, self.f_stick_y_hz)
        if self.lip_model == "flip":
            # tuned with the lip resting under the paper's arm force: k_x and k_n are the hardware's,
            # and at another arm force the modes move with the lip's rest attitude
            f_ratio = NECK_TUNING_F0 / self.F0
            k_x, k_n, f_x, f_y = solve_stick_stiffness_neck(self, F_x0 * f_ratio, F_y0 * f_ratio, k_x, k_n)
            stick_hz = (f_x, f_y)
            phi_rest, _, K, px, py = neck_rest(self, k_x, k_n, F_x0, F_y0)
            # the stop's damper on the attitude rate phi_y v_y gives the y stick mode zeta_stop
            c_s = 2 * self.zeta_stop * self.m_y * 2 * math.pi * self.f_stick_y_hz / (py * py) if py != 0.0 else 0.0
            # its damping rate bound: the rank-one c_s phi_q phi_q^T over the masses, q = (x, y, x_E)
            pE = l * self.k_c * math.cos(phi_rest) / K
            c_s_rate = c_s * (px * px / self.m_x + py * py / self.m_y + pE * pE / self.m_lip)
        derived = {
            "l": l,
            "k_a": k_a,
            "k_t": k_t,
            "tan_h": tan_h,
            "k_x": k_x,
            "k_n": k_n,
            "c_x": 2 * self.zeta_x * math.sqrt(k_x * self.m_x),
            "c_n": 2 * self.zeta_n * math.sqrt(k_n * self.m_y),
            "mu_0": mu_0,
            "F_x0": F_x0,
            "F_y0": F_y0,
            "c_s": c_s,
            "phi_rest": phi_rest,
            "stick_hz": stick_hz,
            "c_s_rate": c_s_rate,
            "N_lo": self.n_lo_frac * self.F0,
            "N_hi": self.n_hi_frac * self.F0,
            "c_t": 2 * self.zeta_lip * math.sqrt(k_t * self.m_lip),
        }
        derived["omega_max"] = omega_bound(self, derived)
        derived["substep_s"] = min(self.max_substep_s, OMEGA_H_MAX / derived["omega_max"])
        for key, value in derived.items():
            object.__setattr__(self, key, value)

    # -- conveniences -----------------------------------------------------------------
    @classmethod
    def spec(cls, field: str) -> ParamSpec:
        """The :class:`ParamSpec` of a numeric field."""
        return _SPEC_BY_FIELD[field]

    @classmethod
    def from_names(cls, values: dict) -> "WiperParameters":
        """Build from structured names (``{"arm.F0": 5.0, "drive.model": "ideal"}``)."""
        by_name = {s.name: s.field for s in PARAMETER_SPECS}
        by_name["drive.model"] = "drive_model"
        by_name["blade.lip_model"] = "lip_model"
        kwargs = {}
        for name, value in values.items():
            if name not in by_name:
                raise ParameterError(
                    f"parameter name {name!r} is not known: must be one of "
                    + ", ".join(sorted(by_name))
                )
            kwargs[by_name[name]] = value
        return cls(**kwargs)

    def to_names(self) -> dict:
        """Parameter values keyed by structured name (inverse of :meth:`from_names`)."""
        out = {s.name: getattr(self, s.field) for s in PARAMETER_SPECS}
        out["drive.model"] = self.drive_model
        out["blade.lip_model"] = self.lip_model
        return out

    def notes(self, stroke_s: float | None = None) -> tuple:
        """Valid settings where the model is outside what it was built for, or leaves a chosen
        feature inert: one sentence each, naming the parameters, what was estimated and what
        would make it hold (hosts show them as warnings). ``stroke_s``, the command's stroke
        time where the caller knows it, adds the check of the reversal against the stroke."""
        out = []
        tan_f = math.tan(math.radians(self.theta_F_deg))
        if self.lip_model == "flip":
            out.extend(self._neck_notes())
        if self.lip_model == "rigid_flip" and tan_f >= self.mu_s:
            out.append(
                f"blade.lip_model = 'rigid_flip' with tan(contact.angle) = tan({self.theta_F_deg:g} deg) = {tan_f:.4g} "
                f">= contact.mu_s = {self.mu_s:.4g}: static friction cannot hold the lip tip against the "
                f"force that turns the lip off its stop (N tan(contact.angle)), so the tip slips first and the "
                f"lip never flips; a flip needs contact.angle < "
                f"{math.degrees(math.atan(self.mu_s)):.4g} deg or contact.mu_s > {tan_f:.4g}")
        # The lip's bending and the neck's rotation are linear springs: a small-deflection model.
        # At the static friction limit on the preload the tip is deflected by mu_s F_y0 / k_t.
        deflection = self.mu_s * abs(self.F_y0) / self.k_t
        if deflection > LIP_DEFLECTION_MAX * self.l:
            out.append(
                f"the lip tip deflects by up to contact.mu_s * F_y0 / k_t = {deflection * 1e3:.3g} mm before it "
                f"slips (arm.F0 = {self.F0:g} N, blade.k_c = {self.k_c:g} N/m, blade.kappa = {self.kappa:g}), "
                f"more than {LIP_DEFLECTION_MAX:g} of the lip's length l = {self.l * 1e3:.3g} mm: the linear lip "
                f"springs do not hold there; keep it below {LIP_DEFLECTION_MAX * self.l * 1e3:.3g} mm (a stiffer lip "
                f"or a lower arm.F0)")
        if abs(self.theta_G) > GLASS_SLOPE_MAX:
            out.append(
                f"contact.theta_G = {self.theta_G:g} is a glass slope of {math.degrees(math.atan(self.theta_G)):.3g} "
                f"deg: the contact geometry is linear in the slope (penetration theta_G x_A - y_A), which holds "
                f"for |contact.theta_G| <= {GLASS_SLOPE_MAX:g} (the slope's sine and tangent within 0.4 % of it)")
        if stroke_s is not None and self.drive_model in ("ramp", "scurve") and self.t_rev_s >= stroke_s:
            out.append(
                f"drive.t_rev = {self.t_rev_s:g} s is not shorter than the command's stroke of {stroke_s:g} s: the "
                f"{self.drive_model} drive never completes a reversal and the arm never reaches the commanded "
                f"speed; choose drive.t_rev < {stroke_s:g} s")
        return tuple(out)

    def _neck_notes(self) -> list:
        """notes() of the compliant lip: its turnover, its validity limit (buckling) and its tuning."""
        out = []
        onset = self.theta_F_deg - self.stop_soft_deg
        tan_s = math.tan(math.radians(onset))
        if tan_s >= self.mu_s:
            out.append(
                f"blade.lip_model = 'flip' with tan(contact.angle - blade.stop_soft) = tan({onset:g} deg) = {tan_s:.4g} "
                f">= contact.mu_s = {self.mu_s:.4g}: static friction cannot hold the lip tip while the lip, its stop "
                f"unloaded, leans at the stop's onset, so the tip is expected to slip before the lip turns over (an "
                f"estimate: the turnover then happens at most in flight); a turnover needs contact.angle < "
                f"{math.degrees(math.atan(self.mu_s)) + self.stop_soft_deg:.4g} deg or contact.mu_s > {tan_s:.4g}")
        N0 = self.F_y0 - self.F_x0 * self.tan_h
        if N0 > NECK_BUCKLING_FRACTION * self.k_c * self.l:
            out.append(
                f"blade.lip_model = 'flip' with a resting contact force of {N0:.3g} N (arm.F0 = {self.F0:g} N) against "
                f"the lip's buckling load blade.k_c * l = {self.k_c * self.l:.3g} N: above {NECK_BUCKLING_FRACTION:g} of "
                f"it the held lip's attitude is close to snapping through and loses its single balance under the "
                f"dynamic loads; a stiffer lip (blade.k_c > {N0 / (NECK_BUCKLING_FRACTION * self.l):.4g} N/m) or a "
                f"lower arm.F0 keeps it")
        if abs(math.degrees(self.phi_rest) - self.theta_F_deg) > NECK_REST_TOL_DEG:
            out.append(
                f"blade.lip_model = 'flip': the preloaded lip rests at {math.degrees(self.phi_rest):.3g} deg, not at "
                f"contact.angle = {self.theta_F_deg:g} deg, which sets the preloads (its stops, blade.stop_soft = "
                f"{self.stop_soft_deg:g} deg, blade.k_c = {self.k_c:g} N/m, blade.kappa = {self.kappa:g}, and arm.F0 = "
                f"{self.F0:g} N balance there); the preloads hold within {NECK_REST_TOL_DEG:g} deg of it")
        fx, fy = self.stick_hz
        if abs(fx / self.f_stick_x_hz - 1.0) > NECK_MODE_TOL or abs(fy / self.f_stick_y_hz - 1.0) > NECK_MODE_TOL:
            out.append(
                f"blade.lip_model = 'flip': the lip's lean couples the stick modes so that no k_x, k_n within a factor "
                f"{NECK_TUNING_SPAN:g} of the fixed lip's give arm.f_stick_x = {self.f_stick_x_hz:g} Hz and "
                f"arm.f_stick_y = {self.f_stick_y_hz:g} Hz; the closest, k_x = {self.k_x:.4g} N/m and k_n = "
                f"{self.k_n:.4g} N/m, give {fx:.4g} and {fy:.4g} Hz")
        return out

    def replace(self, **changes) -> "WiperParameters":
        """A copy with some fields changed (validated again)."""
        kwargs = {f.name: getattr(self, f.name) for f in fields(self)}
        kwargs.update(changes)
        return WiperParameters(**kwargs)
