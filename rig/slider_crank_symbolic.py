"""SymPy derivation of the slider-crank Lagrange equation (thesis Eqs. 3.1-3.27).

:func:`derive` builds the kinetic and potential energies from the body positions of Eqs. 3.3,
3.7 and 3.18 (no hand differentiation), forms ``L = T - V`` (Eq. 3.24) and applies the
Euler-Lagrange equation (3.26) with the generalised force of Eq. 3.25 obtained by differentiating
the piston position. The result is lambdified for numerical checks of :mod:`rig.slider_crank`.

Findings about the printed equations (checked by tests/test_rig_slider_crank.py):

* Eqs. 3.5, 3.16, 3.20 (the kinetic energies) and 3.23 (potential) agree with the
  position-derived energies.
* Eq. 3.27's theta'' coefficient equals J(theta) (correct), and its gravity and right-hand
  side are correct, but its theta'**2 coefficient is the derivative of J taken with
  ``c = sqrt(l_2^2 - l_1^2 sin^2 theta)`` (Eq. 3.13) held constant. The correct coefficient is
  ``J'/2``; the printed one lacks ``(dJ/dc)(dc/dtheta)/2`` with ``dc/dtheta =
  -l_1^2 sin theta cos theta / c``, i.e. the terms of the I_cr, m_cr and m_p parts that carry
  ``c`` (see :func:`printed_eq_3_27` and :func:`missing_dc_terms`).
* Typos in the intermediate lines of Eq. 3.27's derivation (they do not reach the final form):
  d/dt(dL/dtheta') has ``m_p l_1^4 cos^2 sin^2 / c`` where ``c^2`` is meant, and
  ``2 m_p l_1^3 sin^2 cos / c`` multiplies theta' where theta'' is meant.
* Eq. 3.28 (four cylinders) prints "=" where "+" joins the inertia and velocity sums and omits
  their theta'' and theta'**2 factors; its force arm uses the firing angles beta_n, which equal
  the crank phases gamma_n modulo 2 pi, so the arm itself is right.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import sympy as sp

PARAM_NAMES: tuple[str, ...] = (
    "m_c",
    "m_cr",
    "m_p",
    "l_1",
    "l_2",
    "r_1",
    "r_2",
    "I_c",
    "I_cr",
    "g",
)


def param_symbols() -> dict[str, sp.Symbol]:
    return {n: sp.Symbol(n, real=True) for n in PARAM_NAMES}


def param_values(p) -> dict[str, float]:
    """Numerical values for :func:`param_symbols` from a ``MechanismParams``."""
    return {
        "m_c": p.crank_mass_kg,
        "m_cr": p.rod_mass_kg,
        "m_p": p.piston_mass_kg,
        "l_1": p.crank_radius_m,
        "l_2": p.rod_length_m,
        "r_1": p.crank_com_m,
        "r_2": p.rod_com_from_pin_m,
        "I_c": p.crank_inertia_kgm2,
        "I_cr": p.rod_inertia_kgm2,
        "g": p.gravity_m_s2,
    }


def _bodies(phi, s):
    """Positions of Eqs. 3.3, 3.7, 3.18 and the rod angle of Eq. 3.9 for crank angle phi."""
    sin_b = s["l_1"] / s["l_2"] * sp.sin(phi)
    cos_b = sp.sqrt(1 - sin_b**2)
    return {
        "xc": s["r_1"] * sp.cos(phi),
        "yc": s["r_1"] * sp.sin(phi),
        "beta": sp.asin(sin_b),
        "xcr": s["l_1"] * sp.cos(phi) + s["r_2"] * cos_b,
        "ycr": (s["l_2"] - s["r_2"]) * sin_b,
        "xp": s["l_1"] * sp.cos(phi) + s["l_2"] * cos_b,
    }


def energies(phases: Sequence = (0,)):
    """(t, theta(t), T, V, piston positions) of the mechanism with crank ``phases``."""
    s, t = param_symbols(), sp.Symbol("t", real=True)
    th = sp.Function("theta", real=True)(t)
    kin, pot, pistons = sp.Integer(0), sp.Integer(0), []
    for gamma in phases:
        b = _bodies(th - gamma, s)
        d = {k: sp.diff(v, t) for k, v in b.items()}
        kin += (
            s["I_c"] * sp.diff(th, t) ** 2
            + s["m_c"] * (d["xc"] ** 2 + d["yc"] ** 2)
            + s["I_cr"] * d["beta"] ** 2
            + s["m_cr"] * (d["xcr"] ** 2 + d["ycr"] ** 2)
            + s["m_p"] * d["xp"] ** 2
        ) / 2  # Eqs. 3.1, 3.2, 3.6, 3.17
        pot += s["g"] * (s["m_c"] * b["yc"] + s["m_cr"] * b["ycr"])  # Eq. 3.22, V_p = 0
        pistons.append(b["xp"])
    return t, th, kin, pot, pistons


@functools.lru_cache(maxsize=4)
def derive(phases: tuple = (0,)) -> dict:
    """theta'' as a SymPy expression in theta, omega, tau, b, c_p, F_1..F_n and the params.

    ``tau``: applied torque; ``b``: crank viscous friction; ``c_p``: slider viscous friction
    (F_B = -c_p x'); ``F_n``: external (gas) force on piston n along +x.
    """
    t, th, kin, pot, pistons = energies(phases)
    theta, omega, alpha = sp.symbols("theta omega alpha", real=True)
    tau, b, c_p = sp.symbols("tau b c_p", real=True)
    forces = sp.symbols(f"F_1:{len(phases) + 1}", real=True)
    th_d = sp.diff(th, t)
    lag = kin - pot  # Eq. 3.24
    lhs = sp.diff(sp.diff(lag, th_d), t) - sp.diff(lag, th)  # Eq. 3.26
    q = tau - b * th_d
    for f, x in zip(forces, pistons, strict=True):
        lever = sp.diff(x, th)
        q += (f - c_p * lever * th_d) * lever  # Eq. 3.25 with dx = lever * dtheta
    eom = (lhs - q).subs({sp.diff(th, t, 2): alpha}).subs({th_d: omega}).subs({th: theta})
    coeff = sp.diff(eom, alpha)
    accel = -eom.subs(alpha, 0) / coeff
    inertia = sp.diff(kin, th_d, 2).subs({th_d: omega}).subs({th: theta})
    potential = pot.subs({th: theta})
    return {
        "accel": accel,
        "inertia": inertia,
        "potential": potential,
        "eom": eom,
        "theta": theta,
        "omega": omega,
        "alpha": alpha,
        "tau": tau,
        "b": b,
        "c_p": c_p,
        "forces": forces,
    }


def lambdify_acceleration(phases: tuple = (0,)) -> Callable[..., float]:
    """``f(theta, omega, tau, b, c_p, F_1..F_n, **params)`` -> theta'' (SymPy-derived)."""
    d, s = derive(tuple(phases)), param_symbols()
    args = [
        d["theta"],
        d["omega"],
        d["tau"],
        d["b"],
        d["c_p"],
        *d["forces"],
        *[s[n] for n in PARAM_NAMES],
    ]
    fn = sp.lambdify(args, d["accel"], modules="numpy", cse=True)

    def accel(theta, omega, tau, b, c_p, forces, params: dict):
        return fn(theta, omega, tau, b, c_p, *forces, *[params[n] for n in PARAM_NAMES])

    return accel


def lambdify_inertia(phases: tuple = (0,)) -> Callable[..., float]:
    """``f(theta, params)`` -> J(theta), the second derivative of T in theta'."""
    d, s = derive(tuple(phases)), param_symbols()
    fn = sp.lambdify([d["theta"], *[s[n] for n in PARAM_NAMES]], d["inertia"], modules="numpy")
    return lambda theta, params: fn(theta, *[params[n] for n in PARAM_NAMES])


def printed_kinetic_energy(c_symbol: sp.Symbol | None = None):
    """(theta, omega, T) of Eqs. 3.5 + 3.16 + 3.20 as printed (Eq. 3.21).

    With ``c_symbol`` the ``c`` of Eq. 3.13 stays a free symbol.
    """
    s = param_symbols()
    theta, omega = sp.symbols("theta omega", real=True)
    l1, l2, r2 = s["l_1"], s["l_2"], s["r_2"]
    sn, co = sp.sin(theta), sp.cos(theta)
    c = c_symbol if c_symbol is not None else sp.sqrt(l2**2 - l1**2 * sn**2)  # Eq. 3.13
    w2 = omega**2
    t_c = s["I_c"] * w2 / 2 + s["m_c"] * s["r_1"] ** 2 * w2 / 2
    t_cr = s["I_cr"] * l1**2 * w2 * co**2 / c**2 / 2 + s["m_cr"] / 2 * (
        l1**2 * w2 * sn**2
        + l1**4 * w2 * r2**2 * co**2 * sn**2 / (l2**2 * c**2)
        + 2 * l1**3 * r2 * w2 * sn**2 * co / (l2 * c)
        + (l2 - r2) ** 2 * l1**2 * w2 * co**2 / l2**2
    )
    t_p = (
        s["m_p"]
        / 2
        * (l1**2 * w2 * sn**2 + l1**4 * w2 * co**2 * sn**2 / c**2 + 2 * l1**3 * w2 * sn**2 * co / c)
    )
    return theta, omega, t_c + t_cr + t_p


def printed_eq_3_27(c_symbol: sp.Symbol | None = None):
    """Eq. 3.27 as printed: (theta, omega, alpha, F, residual LHS - RHS); F = F_E + F_B.

    With ``c_symbol`` the printed ``c`` stays a free symbol (to show the form is the
    c-constant derivation); otherwise ``c = sqrt(l_2^2 - l_1^2 sin^2 theta)``.
    """
    s = param_symbols()
    theta, omega, alpha, f = sp.symbols("theta omega alpha F", real=True)
    m_c, m_cr, m_p, l1, l2, r1, r2 = (
        s[k] for k in ("m_c", "m_cr", "m_p", "l_1", "l_2", "r_1", "r_2")
    )
    i_c, i_cr, g = s["I_c"], s["I_cr"], s["g"]
    sn, co = sp.sin(theta), sp.cos(theta)
    c = c_symbol if c_symbol is not None else sp.sqrt(l2**2 - l1**2 * sn**2)
    a_coef = (
        i_c
        + m_c * r1**2
        + l1**2 * co**2 * (i_cr / c**2 + m_cr * (l2 - r2) ** 2 / l2**2)
        + l1**2 * sn**2 * (m_cr + m_p)
        + l1**3
        / c
        * sn**2
        * co
        * (m_cr * l1 * r2**2 / (l2**2 * c) * co + 2 * m_cr * r2 / l2 + m_p * l1 / c * co + 2 * m_p)
    )
    k = l1 * r2 / (l2 * c)
    w_coef = (
        m_cr
        * l1**2
        * sn
        * co
        * (
            -i_cr / (m_cr * c**2)
            + 1
            - k**2 * sn**2
            + k**2 * co**2
            + 2 * k * co
            - (l2 - r2) ** 2 / l2**2
        )
        - m_cr * l1**3 * r2 * sn**3 / (l2 * c)
        + m_p
        * l1**2
        * sn
        * co
        * (1 - l1**2 / c**2 * sn**2 + l1**2 / c**2 * co**2 + 2 * l1 / c * co)
        - m_p * l1**3 * sn**3 / c
    )
    grav = g * co * (m_c * r1 + m_cr * (l2 - r2) * l1 / l2)
    rhs = -f * (1 + l1 * co / c) * l1 * sn
    return theta, omega, alpha, f, a_coef * alpha + w_coef * omega**2 + grav - rhs


def c_constant_eq_3_27():
    """The Lagrange equation from the printed L (Eq. 3.24) with ``c`` held constant.

    Returns (theta, omega, alpha, F, c, residual); ``c`` is the constant symbol.
    """
    c = sp.Symbol("c", positive=True)
    theta, omega, t_c = printed_kinetic_energy(c)
    s = param_symbols()
    pot = (
        s["g"]
        * (s["m_c"] * s["r_1"] + s["m_cr"] * (s["l_2"] - s["r_2"]) * s["l_1"] / s["l_2"])
        * sp.sin(theta)
    )  # Eq. 3.23
    alpha, f = sp.symbols("alpha F", real=True)
    lag = t_c - pot
    p_w = sp.diff(lag, omega)
    dt_p_w = sp.diff(p_w, theta) * omega + sp.diff(p_w, omega) * alpha  # d/dt, c fixed
    rhs = -f * (1 + s["l_1"] * sp.cos(theta) / c) * s["l_1"] * sp.sin(theta)  # Eq. 3.25
    return theta, omega, alpha, f, c, dt_p_w - sp.diff(lag, theta) - rhs


def missing_dc_terms():
    """(theta, omega, expr): correct Lagrange LHS minus printed Eq. 3.27 LHS.

    Equals ``(dJ/dc)(dc/dtheta) omega^2 / 2`` with J written in terms of c as printed.
    """
    c = sp.Symbol("c", positive=True)
    theta, omega, t_c = printed_kinetic_energy(c)
    s = param_symbols()
    c_expr = sp.sqrt(s["l_2"] ** 2 - s["l_1"] ** 2 * sp.sin(theta) ** 2)
    j_c = sp.diff(t_c, omega, 2)
    expr = sp.diff(j_c, c).subs(c, c_expr) * sp.diff(c_expr, theta) * omega**2 / 2
    return theta, omega, expr


def lambdify_printed_eq_3_27() -> Callable[..., float]:
    """``f(theta, omega, F, params)`` -> theta'' solved from the printed Eq. 3.27."""
    theta, omega, alpha, f, res = printed_eq_3_27()
    s = param_symbols()
    accel = -res.subs(alpha, 0) / sp.diff(res, alpha)
    fn = sp.lambdify(
        [theta, omega, f, *[s[n] for n in PARAM_NAMES]], accel, modules="numpy", cse=True
    )
    return lambda th, om, force, params: fn(th, om, force, *[params[n] for n in PARAM_NAMES])
