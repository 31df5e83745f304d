"""Kim & Shin (1983): adaptive model following control (AMFC), Section II.

Reference model per joint, eqs. (3)-(4): ``x'' + 2 zeta w x' + w^2 x = w^2 r``, state
``x = [x_p; x_v]``. The plant state is ``y = [q; qd]`` and the generalised error is
``e = x - y`` (5). With ``P`` solving the Lyapunov equation (13)
``A_m^T P + P A_m = -Q`` and ``H = B_m^T P`` (12), the adaptation signal is ``v = H e`` (7).

Control, eq. (6)::

    u = [-K_y + dK_y] y + [K_r + dK_r] r

with the linear model-following gains ``K_y = -B_p^+ (A_m - A_p)``, ``K_r = B_p^+ B_m``
computed from the inertia ``D`` at one typical configuration. Since ``B_p = [0; D^-1]``,
``B_p^+ = [0, D]`` and so ``K_y = [D w^2, 2 zeta w D]``, ``K_r = D w^2``. No other model is
used at run time.

Adaptation, eqs. (10)-(11), discretised with the sample period ``T``::

    dK_y = sum_k T F v (G y)^T + F' v (G y)^T + dK_y(0)
    dK_r = sum_k T M v (N r)^T + M' v (N r)^T + dK_r(0)

Decoupled (default): joint ``i`` uses only its own ``v_i``, ``q_i``, ``qd_i`` and ``r_i``, so
each joint has the paper's three adaptation loops ``dK_p``, ``dK_v``, ``dK_r`` and ``K_y``,
``K_r`` are taken diagonal. ``decoupled=False`` uses full ``n x n`` ``F``, ``F'``, ``M``,
``M'``, ``N`` and ``2n x 2n`` ``G`` and the full ``D``.

Implementation note: the integrator state is stored with the linear gain already folded in
(``I_p = dK_p,integral - K_p``), and ``T F g`` is premultiplied. One decoupled step then costs
14 multiplications and 11 additions per joint (the paper's Table IV: ``14n`` and ``13n``);
``adaptarm bench`` counts them by running :meth:`step` on counting scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.base.schema import key
from adaptarm.control.controllers.base import (
    Measurement,
    ReferenceSample,
    VelocityFromPosition,
    gain_vector,
    velocity_source,
)
from adaptarm.control.controllers.config import ControllerConfig
from adaptarm.control.twin_state import TwinState
from adaptarm.model.robots import Robot

__all__ = [
    "ADAPTATION_PER_INERTIA",
    "default_gains",
    "from_config",
    "KimShinAMFC",
    "KimShinConfig",
    "lyapunov_P",
    "reference_model_P",
]


def lyapunov_P(a_m: np.ndarray, q: np.ndarray) -> np.ndarray:
    """P solving ``A_m^T P + P A_m = -Q`` (eq. 13); raises if A_m is not Hurwitz or P not SPD."""
    if np.any(np.linalg.eigvals(a_m).real >= 0):
        raise ConfigError("controller.damping_ratio", "the reference model is not asymptotically stable")
    from scipy.linalg import solve_continuous_lyapunov  # imported here: SciPy costs 0.3 s of start-up

    p = solve_continuous_lyapunov(a_m.T, -q)
    p = 0.5 * (p + p.T)
    if np.linalg.eigvalsh(p)[0] <= 0:
        raise ConfigError("controller.Q", "the Lyapunov solution is not positive definite")
    return p


def reference_model_P(
    omega: np.ndarray, zeta: np.ndarray, q_position: np.ndarray, q_velocity: np.ndarray
) -> np.ndarray:
    """:func:`lyapunov_P` (eq. 13) of the decoupled reference model (eq. 4) and a diagonal ``Q``, in closed form.

    Per joint, with ``A = [[0, 1], [-a, -b]]`` (``a = w^2``, ``b = 2 zeta w``) and
    ``Q = diag(q_p, q_v)``, the entries of ``A^T P + P A = -Q`` give ``p12 = q_p / (2 a)``,
    ``p22 = (q_v + 2 p12) / (2 b)`` and ``p11 = a p22 + b p12``. Every input is positive, so
    ``A`` is Hurwitz and ``P`` positive definite. Elementwise arithmetic, not LAPACK's
    Bartels-Stewart solver, whose rounding follows the BLAS kernel the CPU selects: ``H`` differed
    in its last bit between two machines, and Kim & Shin's sensitive 1 ms loop made that a
    different tracking error (tests/test_kim_shin.py).

    Returns
    -------
    ndarray (2n, 2n)
        ``[[diag p11, diag p12], [diag p12, diag p22]]``.
    """
    a, b = omega * omega, 2.0 * zeta * omega
    p12 = q_position / (2.0 * a)
    p22 = (q_velocity + 2.0 * p12) / (2.0 * b)
    p11 = a * p22 + b * p12
    return np.block([[np.diag(p11), np.diag(p12)], [np.diag(p12), np.diag(p22)]])


def _nonneg(field: str, value, n: int, *, strict: bool, max_value: float = 1e12) -> np.ndarray:
    return gain_vector(field, value, n, strict=strict, max_value=max_value)


class KimShinAMFC(TwinState):
    """Adaptive model following control (Kim & Shin 1983).

    Parameters
    ----------
    model_robot : Robot
        Used once, to compute ``K_y`` and ``K_r`` from ``D(q_design)`` with no payload.
    natural_frequency_rad_s, damping_ratio : float or (n,)
        The reference model (3); must match the reference trajectory's model.
    Q_position, Q_velocity : float or (n,)
        Diagonal of ``Q`` (paper: 10 and 1).
    F, F_prime, M, M_prime : float, (n,) or (n, n)
        Adaptation gains: integral (F, M) and proportional (F', M'), positive semidefinite
        (n x n matrices only with ``decoupled=False``)
        (the paper asks F, M > 0; zero switches that adaptation off).
    G_position, G_velocity, N : float or (n,)
        Weights on ``q``, ``qd`` and ``r`` in (10)-(11), > 0 (``N`` may be an n x n matrix
        with ``decoupled=False``).
    G : (2n, 2n), optional
        A full, positive definite ``G`` (needs ``decoupled=False``); replaces the diagonal one.
    q_design_rad : (n,), optional
        Configuration for ``K_y``, ``K_r`` (default: ``model_robot.poses["design"]`` if present,
        else the robot's home pose). ``natural_frequency_rad_s`` and ``damping_ratio`` with
        ``D(q_design)`` are this controller's loop-bandwidth form: ``K_p = w^2 D``,
        ``K_v = 2 zeta w D``.
    decoupled : bool
        Per-joint design (default) or full matrices.

    Attributes
    ----------
    signals : dict
        ``dK_p``, ``dK_v``, ``dK_r`` (n,) (total adaptive gains) and ``v`` (n,).
    """

    def __init__(
        self,
        model_robot: Robot,
        *,
        natural_frequency_rad_s=3.0,
        damping_ratio=1.0,
        Q_position=10.0,
        Q_velocity=1.0,
        F=1.0,
        F_prime=0.0,
        M=1.0,
        M_prime=0.0,
        G_position=1.0,
        G_velocity=1.0,
        N=1.0,
        G=None,
        q_design_rad=None,
        decoupled: bool = True,
        velocity_filter_cutoff_hz: float = 50.0,
        name: str = "kim_shin_amfc",
    ) -> None:
        n = model_robot.n
        self.robot = model_robot
        self.name = name
        self.n = n
        self.omega = _nonneg(
            "controller.natural_frequency_rad_s", natural_frequency_rad_s, n, strict=True, max_value=1e4
        )
        self.zeta = _nonneg("controller.damping_ratio", damping_ratio, n, strict=True, max_value=1e3)
        qp = _nonneg("controller.Q_position", Q_position, n, strict=True)
        qv = _nonneg("controller.Q_velocity", Q_velocity, n, strict=True)
        self.decoupled = bool(decoupled)
        # Adaptation gains: numbers or vectors (diagonal), or full matrices when not decoupled.
        self.gain_matrices: dict[str, np.ndarray] = {}
        for gain, value, definite in (
            ("F", F, False),
            ("F_prime", F_prime, False),
            ("M", M, False),
            ("M_prime", M_prime, False),
            ("N", N, True),
        ):
            mat = self._gain(f"controller.{gain}", value, n, definite)
            self.gain_matrices[gain] = mat
            setattr(self, gain, np.diag(mat).copy())
        self.G_position = _nonneg("controller.G_position", G_position, n, strict=True)
        self.G_velocity = _nonneg("controller.G_velocity", G_velocity, n, strict=True)
        if G is None:
            self.gain_matrices["G"] = np.diag(np.concatenate([self.G_position, self.G_velocity]))
        else:
            self.gain_matrices["G"] = self._gain("controller.G", G, 2 * n, True, matrix_only=True)
        if q_design_rad is None:
            q_design_rad = model_robot.poses.get("design", model_robot.home_pose)
        self.q_design_rad = model_robot.check_configuration("controller.q_design_deg", q_design_rad)

        # Reference model and Lyapunov design, eqs. (4), (12), (13).
        z, w = np.zeros((n, n)), self.omega
        self.A_m = np.block([[z, np.eye(n)], [-np.diag(w**2), -np.diag(2 * self.zeta * w)]])
        self.B_m = np.vstack([z, np.diag(w**2)])
        self.Q = np.diag(np.concatenate([qp, qv]))
        self.P = reference_model_P(w, self.zeta, qp, qv)  # = lyapunov_P(A_m, Q), in closed form
        self.H = self.B_m.T @ self.P  # (n, 2n); every product but one per entry is an exact zero

        # Linear model-following gains from D(q_design), eq. below (13).
        D = self._inertia(self.q_design_rad)
        if self.decoupled:
            D = np.diag(np.diag(D))
        a_p = np.block([[z, np.eye(n)], [z, z]])
        b_p_pinv = np.hstack([z, D])  # (B_p^T B_p)^-1 B_p^T with B_p = [0; D^-1]
        self.K_y = -b_p_pinv @ (self.A_m - a_p)  # (n, 2n) = [K_p, K_v]
        self.K_r = b_p_pinv @ self.B_m  # (n, n)
        self.velocity_filter = VelocityFromPosition(velocity_filter_cutoff_hz)
        self.signals: dict[str, np.ndarray] = {}

    def native_state_names(self) -> tuple[str, ...]:
        """The velocity filter's state, the integrator states (per joint, or the full matrices),
        the last total gains (decoupled) and the logged ``v`` and adaptive gains."""
        own = ("Ip", "Iv", "Ir", "_gp", "_gv", "_gr") if self.decoupled else ("Iy", "Ir_full")
        return self.nested_state_names("velocity_filter") + own + ("_v", "_dKp", "_dKv", "_dKr")

    def native_args(self) -> dict:
        """The keyword arguments of the C++ twin ``adaptarm_native.KimShinAMFC``: the Lyapunov
        design ``H``, the linear gains, the adaptation gains as diagonals and as matrices."""
        g = {k: np.asarray(v, dtype=float) for k, v in self.gain_matrices.items()}
        return {
            "decoupled": bool(self.decoupled),
            "H": np.asarray(self.H, dtype=float),
            "K_y": np.asarray(self.K_y, dtype=float),
            "K_r": np.asarray(self.K_r, dtype=float),
            "F": self.F,
            "F_prime": self.F_prime,
            "M": self.M,
            "M_prime": self.M_prime,
            "N": self.N,
            "G_position": self.G_position,
            "G_velocity": self.G_velocity,
            "F_mat": g["F"],
            "F_prime_mat": g["F_prime"],
            "M_mat": g["M"],
            "M_prime_mat": g["M_prime"],
            "N_mat": g["N"],
            "G_mat": g["G"],
            "velocity_filter_cutoff_hz": float(self.velocity_filter.cutoff_hz),
            "name": self.name,
        }

    def _gain(self, field: str, value, size: int, definite: bool, *, matrix_only: bool = False) -> np.ndarray:
        """A gain as a size x size matrix: from a number or vector (diagonal), or a full matrix."""
        arr = np.array(value, dtype=float)
        if arr.ndim < 2:
            if matrix_only:
                raise ConfigError(field, f"expected a {size}x{size} matrix")
            return np.diag(_nonneg(field, value, size, strict=definite))
        if self.decoupled:
            raise ConfigError(field, "a full matrix needs controller.decoupled = false")
        if arr.shape != (size, size) or not np.all(np.isfinite(arr)):
            raise ConfigError(field, f"expected a finite {size}x{size} matrix, got shape {arr.shape}")
        if not np.allclose(arr, arr.T, atol=1e-12 * max(1.0, np.abs(arr).max())):
            raise ConfigError(field, "must be symmetric")
        eig = np.linalg.eigvalsh(arr)
        if (definite and eig[0] <= 0) or eig[0] < -1e-12 * max(1.0, eig[-1]):
            raise ConfigError(
                field,
                f"must be positive {'definite' if definite else 'semidefinite'} (eigenvalue {eig[0]:.3g})",
            )
        return arr

    def _inertia(self, q: np.ndarray) -> np.ndarray:
        bare = self.robot.with_payload(None)
        return bare.mass_matrix(q)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, t_s: float, measurement: Measurement, sample_period_s: float, *, dtype=float) -> None:
        """Zero the adaptive gains (the pre-roll then builds ``dK(0)``)."""
        T = float(sample_period_s)
        self.T = T
        n = self.n
        self.velocity_filter.reset(measurement.q, T)
        if self.decoupled:
            hp, hv = np.diag(self.H[:, :n]), np.diag(self.H[:, n:])
            self._h = (hp.astype(dtype), hv.astype(dtype))
            # Premultiplied integral and proportional coefficients.
            self._ai = tuple(
                (T * g).astype(dtype)
                for g in (self.F * self.G_position, self.F * self.G_velocity, self.M * self.N)
            )
            self._ap = tuple(
                g.astype(dtype)
                for g in (
                    self.F_prime * self.G_position,
                    self.F_prime * self.G_velocity,
                    self.M_prime * self.N,
                )
            )
            # Integrator states with the linear gains folded in.
            self.Ip = (-np.diag(self.K_y[:, :n])).astype(dtype)
            self.Iv = (-np.diag(self.K_y[:, n:])).astype(dtype)
            self.Ir = np.diag(self.K_r).astype(dtype)
            self._kp_lin = np.diag(self.K_y[:, :n]).copy()
            self._kv_lin = np.diag(self.K_y[:, n:]).copy()
            self._kr_lin = np.diag(self.K_r).copy()
        else:
            self.Iy = -self.K_y.copy()
            self.Ir_full = self.K_r.copy()
            g = self.gain_matrices
            self._Fm, self._Fpm, self._Mm, self._Mpm = g["F"], g["F_prime"], g["M"], g["M_prime"]
            self._Gm, self._Nm = g["G"], g["N"]
        self._dKp = np.zeros(n)
        self._dKv = np.zeros(n)
        self._dKr = np.zeros(n)
        self._v = np.zeros(n)
        self.signals = {"dK_p": self._dKp, "dK_v": self._dKv, "dK_r": self._dKr, "v": self._v}

    # ------------------------------------------------------------------ one sample
    def step(self, t_s: float, measurement: Measurement, reference: ReferenceSample) -> np.ndarray:
        q = measurement.q
        qd = velocity_source(measurement, self.velocity_filter)
        if not self.decoupled:
            return self._step_full(q, qd, reference)
        u, v = self.adapt(q, qd, reference.q, reference.qd, reference.r)
        # Log the adaptive parts (total gain minus the linear one), outside the counted core.
        self._v[:] = v
        np.add(self._gp, self._kp_lin, out=self._dKp)
        np.add(self._gv, self._kv_lin, out=self._dKv)
        np.subtract(self._gr, self._kr_lin, out=self._dKr)
        return u

    def adapt(self, q, qd, x_p, x_v, r):
        """The decoupled AMFC core on arrays of any numeric dtype; returns ``(u, v)``.

        Counted by ``adaptarm bench``: 14 multiplications and 11 additions per joint.
        """
        hp, hv = self._h
        aip, aiv, air = self._ai
        app, apv, apr = self._ap
        v = hp * (x_p - q) + hv * (x_v - qd)  # (7): 2 mul, 3 add
        vq, vqd, vr = v * q, v * qd, v * r  # 3 mul
        self.Ip += aip * vq  # (10) integral part: 1 mul, 1 add (each of three)
        self.Iv += aiv * vqd
        self.Ir += air * vr  # (11)
        gp = self.Ip + app * vq  # total gain -K_p + dK_p: 1 mul, 1 add (each of three)
        gv = self.Iv + apv * vqd
        gr = self.Ir + apr * vr
        u = gp * q + gv * qd + gr * r  # (6): 3 mul, 2 add
        self._gp, self._gv, self._gr = gp, gv, gr
        return u, v

    def _step_full(self, q, qd, reference: ReferenceSample) -> np.ndarray:
        n = self.n
        y = np.concatenate([q, qd])
        x = np.concatenate([reference.q, reference.qd])
        r = reference.r
        v = self.H @ (x - y)
        gy, nr = self._Gm @ y, self._Nm @ r
        self.Iy += self.T * np.outer(self._Fm @ v, gy)
        self.Ir_full += self.T * np.outer(self._Mm @ v, nr)
        ky = self.Iy + np.outer(self._Fpm @ v, gy)
        kr = self.Ir_full + np.outer(self._Mpm @ v, nr)
        self._v[:] = v
        self._dKp[:] = np.diag(ky[:, :n] + self.K_y[:, :n])
        self._dKv[:] = np.diag(ky[:, n:] + self.K_y[:, n:])
        self._dKr[:] = np.diag(kr - self.K_r)
        return ky @ y + kr @ r


ADAPTATION_PER_INERTIA = 2000.0  # F_i / D_ii and M_i / D_ii of the defaults


@dataclass(frozen=True)
class KimShinConfig(ControllerConfig):
    """``type = "kim_shin"``: adaptive model following control (Kim & Shin 1983).

    Defaults scale with the arm (the loop-bandwidth form of the other controllers): the
    reference model's ``omega`` is the reference's own when it is a ``reference_model``, else
    :data:`~adaptarm.control.controllers.base.DEFAULT_BANDWIDTH_RAD_S`; the adaptation gains not
    given are ``F_i = F_per_inertia * D_ii(q_design)`` (and so on for ``M``, ``F'``, ``M'``), so
    the adaptive gains move at the same rate relative to the linear ``K_p = omega^2 D`` on every
    joint of every arm. The paper's scenarios give every gain explicitly.
    """

    type: str = key("kim_shin", "str", "", "Controller type.")
    natural_frequency_rad_s: float = key(
        None,
        "floats",
        "rad/s",
        "Reference-model omega (eq. 3); default the reference model's, else the bandwidth 20 rad/s.",
        optional=True,
    )
    damping_ratio: float = key(1.0, "floats", "", "Reference-model zeta (eq. 3).")
    Q_position: float = key(10.0, "floats", "", "diag(Q), position entries (eq. 13).")
    Q_velocity: float = key(1.0, "floats", "", "diag(Q), velocity entries (eq. 13).")
    F: float = key(
        None,
        "matrix",
        "",
        "Integral feedback adaptation gain (eq. 10); default F_per_inertia * D_ii.",
        optional=True,
    )
    F_prime: float = key(
        None,
        "matrix",
        "",
        "Proportional feedback adaptation gain (eq. 10); default F_prime_per_inertia * D_ii.",
        optional=True,
    )
    M: float = key(
        None,
        "matrix",
        "",
        "Integral feedforward adaptation gain (eq. 11); default M_per_inertia * D_ii.",
        optional=True,
    )
    M_prime: float = key(
        None,
        "matrix",
        "",
        "Proportional feedforward adaptation gain (eq. 11); default M_prime_per_inertia * D_ii.",
        optional=True,
    )
    F_per_inertia: float = key(
        ADAPTATION_PER_INERTIA,
        "float",
        "",
        "F per unit of D_ii(q_design), when F is not given.",
        min_value=0.0,
    )
    F_prime_per_inertia: float = key(
        0.0, "float", "", "F' per unit of D_ii(q_design), when F_prime is not given.", min_value=0.0
    )
    M_per_inertia: float = key(
        ADAPTATION_PER_INERTIA,
        "float",
        "",
        "M per unit of D_ii(q_design), when M is not given.",
        min_value=0.0,
    )
    M_prime_per_inertia: float = key(
        0.0, "float", "", "M' per unit of D_ii(q_design), when M_prime is not given.", min_value=0.0
    )
    G_position: float = key(1.0, "floats", "", "Weight G on q (eq. 10).")
    G_velocity: float = key(1.0, "floats", "", "Weight G on qd (eq. 10).")
    N: float = key(1.0, "matrix", "", "Weight N on r (eq. 11).")
    decoupled: bool = key(True, "bool", "", "Per-joint adaptation loops (else full matrices).")


def default_gains(ctx, cfg: KimShinConfig) -> dict:
    """``natural_frequency_rad_s``, ``F``, ``F_prime``, ``M``, ``M_prime``: given, or scaled with the arm."""
    from adaptarm.control.controllers.base import DEFAULT_BANDWIDTH_RAD_S
    from adaptarm.model.trajectories import ReferenceModel

    omega = cfg.natural_frequency_rad_s
    if omega is None:
        ref = ctx.reference
        omega = ref.omega if isinstance(ref, ReferenceModel) else DEFAULT_BANDWIDTH_RAD_S
    d = np.diag(ctx.robot.with_payload(None).mass_matrix(ctx.design_pose()))
    out = {"natural_frequency_rad_s": omega}
    for name in ("F", "F_prime", "M", "M_prime"):
        given = getattr(cfg, name)
        out[name] = given if given is not None else getattr(cfg, f"{name}_per_inertia") * d
    return out


def from_config(ctx, cfg: KimShinConfig) -> KimShinAMFC:
    """Build from a scenario; the design must use the reference model the arm follows."""
    from adaptarm.model.trajectories import ReferenceModel

    gains = default_gains(ctx, cfg)
    amfc = KimShinAMFC(
        ctx.robot,
        damping_ratio=cfg.damping_ratio,
        Q_position=cfg.Q_position,
        Q_velocity=cfg.Q_velocity,
        G_position=cfg.G_position,
        G_velocity=cfg.G_velocity,
        N=cfg.N,
        q_design_rad=ctx.design_pose(),
        decoupled=cfg.decoupled,
        velocity_filter_cutoff_hz=cfg.velocity_filter_cutoff_hz,
        **gains,
    )
    ref = ctx.reference
    if isinstance(ref, ReferenceModel):
        for name, ours, theirs in (
            ("natural_frequency_rad_s", amfc.omega, ref.omega),
            ("damping_ratio", amfc.zeta, ref.zeta),
        ):
            if not np.allclose(ours, theirs):
                raise ConfigError(
                    f"controller.{name}",
                    f"{getattr(cfg, name) if getattr(cfg, name) is not None else gains.get(name)} differs from reference.{name} "
                    f"{getattr(ctx.scenario.reference, name)}: the AMFC design needs the reference model "
                    "it follows",
                )
    return amfc
