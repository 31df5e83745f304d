"""The papers' printed model equations against Pinocchio: the typos we correct, shown numerically.

Kim & Shin (1983) print d11 of the PUMA 600 in Paul's pseudo-inertia notation; Egeland (1987)
prints the model (26)-(30) of his three-joint arm. Each printed expression is evaluated at
random configurations and compared with Pinocchio's model built from the same numbers
(``puma600`` from Table I, ``egeland3`` from ``docs/robots.md``): the corrected expression
agrees to 1e-9, the printed one does not.
"""

import numpy as np
import pinocchio as pin
import pytest

from adaptarm.model import robots
from adaptarm.model.payload import Payload

# ---------------------------------------------------------------- Kim & Shin (1983), d11
# Paul's pseudo-inertia J_i of link i about its frame origin: J_i11..J_i33 are Table I's
# second moments, J_i14, J_i24, J_i34 = m_i (x, y, z)_bar, J_i44 = m_i.
M1, M2, M3 = 2.27, 15.91, 11.36
J111, J133 = 0.00376, 0.0169
J211, J222, J233, J214, J234, J244 = 0.9897, 0.1237, 0.1237, M2 * -0.216, 0.0, M2
J311, J322, J333, J334, J344 = 0.0074, 0.0074, 0.7067, M3 * 0.216, M3
A2, D2 = 0.432, 0.149  # docs/robots.md gives the source of d2


def kim_shin_d11(q, *, fix_mass: bool, fix_c23: bool) -> float:
    """Kim & Shin's printed d11; ``fix_mass``: J344 d2^2 for J334 d2^2; ``fix_c23``: C23^2 for C2^2."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
    return (
        J111 + J133 + J233 + 2 * J234 * A2 + J244 * D2**2
        + J322 + J333 + (J344 if fix_mass else J334) * D2**2
        + (J211 + 2 * J214 * A2 + J244 * A2**2 + J344 * A2**2) * c2**2
        + J222 * s2**2 + (J311 - J333) * (c23 if fix_c23 else c2) ** 2
        + 2 * J334 * A2 * c2 * s23
    )  # fmt: skip


def test_kim_shin_d11_with_both_fixes_matches_pinocchio_and_as_printed_does_not():
    arm = robots.get("puma600")
    rng = np.random.default_rng(12)
    worst = {key: 0.0 for key in ((True, True), (False, True), (True, False), (False, False))}
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 3)
        m00 = arm.mass_matrix(q)[0, 0]
        for fm, fc in worst:
            worst[fm, fc] = max(worst[fm, fc], abs(kim_shin_d11(q, fix_mass=fm, fix_c23=fc) - m00))
    assert worst[True, True] < 1e-9
    # Each typo alone is visible: J334 d2^2 is off by (m3 z3 - m3) d2^2 = -0.198 kg m^2 everywhere.
    assert worst[False, True] == pytest.approx(abs(J344 - J334) * D2**2, rel=1e-9)
    assert worst[True, False] > 0.05 and worst[False, False] > 0.1


# ---------------------------------------------------------------- Egeland (1987), (26)-(30)
def egeland_coefficients(m_load_kg: float) -> dict[str, float]:
    """J11, J22, J23, J33, M2, M3 of (26)-(30) for ``egeland3`` (rods, a point load at the tip).

    Link 2 (10 kg, 0.5 m) and link 3 (6 kg, 0.5 m) are uniform rods with no inertia about their
    own axis; joint 1 carries 20 kg with 1.0 kg m^2 about the vertical.
    """
    g = 9.81
    m2, m3, a2, a3 = 10.0, 6.0, 0.5, 0.5
    i2, i3 = m2 * a2**2 / 12, m3 * a3**2 / 12
    return {
        "J11": 1.0,
        "J22": i2 + m2 * (a2 / 2) ** 2 + (m3 + m_load_kg) * a2**2,
        "J23": (m3 * a3 / 2 + m_load_kg * a3) * a2,
        "J33": i3 + m3 * (a3 / 2) ** 2 + m_load_kg * a3**2,
        "M2": g * (m2 * a2 / 2 + (m3 + m_load_kg) * a2),
        "M3": g * (m3 * a3 / 2 + m_load_kg * a3),
    }


def egeland_model(q, qd, c, *, printed: bool) -> tuple[np.ndarray, np.ndarray]:
    """M and n of (26)-(30); ``printed=False`` applies the three corrections."""
    c2, s2, c3, s3 = np.cos(q[1]), np.sin(q[1]), np.cos(q[2]), np.sin(q[2])
    c23, s23 = np.cos(q[1] + q[2]), np.sin(q[1] + q[2])
    J11, J22, J23, J33, M2_, M3_ = (c[k] for k in ("J11", "J22", "J23", "J33", "M2", "M3"))
    j1 = J11 + J22 * c2**2 + J33 * c23**2 + (1.0 if printed else 2.0) * J23 * c2 * c23  # (27)
    M = np.array(
        [
            [j1, 0.0, 0.0],
            [0.0, J22 + 2 * J23 * c3 + J33, J23 * c3 + J33],
            [0.0, J23 * c3 + J33, J33],
        ]
    )  # (26)
    d1, d2, d3 = qd
    n1 = 2 * (J23 * s2 * c23 + J22 * s2 * c2) * d1 * d2 + 2 * (J23 * s23 * c2 + J33 * s23 * c23) * d1 * (
        d2 + d3
    )  # (28)
    n2 = (
        -(J23 * (c23 * s2 + c2 * s23) + J22 * c2 * s2 + J33 * c23 * s23) * d1**2
        + J23 * s3 * d3**2
        + (0.0 if printed else 2 * J23 * s3 * d2 * d3)
        + M2_ * c2
        + (2.0 if printed else 1.0) * M3_ * c23
    )  # (29)
    n3 = -(J23 * c2 * s23 + J33 * c23 * s23) * d1**2 - J23 * s3 * d2**2 + M3_ * c23  # (30)
    return M, np.array([n1, n2, n3])


@pytest.mark.parametrize("m_load_kg", [0.0, 2.0])
def test_egeland_model_26_30_corrected_matches_pinocchio_and_printed_does_not(m_load_kg):
    arm = robots.get("egeland3").with_payload(Payload.point_mass(m_load_kg) if m_load_kg else None)
    model, data = arm.model, arm.model.createData()
    c = egeland_coefficients(m_load_kg)
    rng = np.random.default_rng(7)
    err_fixed = err_m_printed = err_n_printed = 0.0
    for _ in range(20):
        q, qd = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3.0, 3.0, 3)
        M_pin = pin.crba(model, data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        n_pin = -pin.nonLinearEffects(model, data, q, qd)  # (25): M qdd = n + tau
        M, n = egeland_model(q, qd, c, printed=False)
        Mp, n_p = egeland_model(q, qd, c, printed=True)
        err_fixed = max(err_fixed, np.abs(M - M_pin).max(), np.abs(n - n_pin).max())
        err_m_printed = max(err_m_printed, np.abs(Mp - M_pin).max())
        err_n_printed = max(err_n_printed, np.abs(n_p - n_pin).max())
    assert err_fixed < 1e-9
    assert err_m_printed > 1e-2 and err_n_printed > 1.0


def test_each_egeland_typo_on_its_own():
    """The (29) velocity term shows only with q2' q3' != 0; 2 M3 C23 only away from C23 = 0."""
    c = egeland_coefficients(2.0)
    q, qd = np.array([0.3, -1.0, 0.8]), np.array([0.0, 1.5, -2.0])
    _, n = egeland_model(q, qd, c, printed=False)
    _, n_p = egeland_model(q, qd, c, printed=True)
    missing = 2 * c["J23"] * np.sin(q[2]) * qd[1] * qd[2]
    extra = c["M3"] * np.cos(q[1] + q[2])
    assert n_p[1] - n[1] == pytest.approx(-missing + extra, rel=1e-12)
    M, _ = egeland_model(q, qd, c, printed=False)
    Mp, _ = egeland_model(q, qd, c, printed=True)
    assert M[0, 0] - Mp[0, 0] == pytest.approx(c["J23"] * np.cos(q[1]) * np.cos(q[1] + q[2]), rel=1e-12)
