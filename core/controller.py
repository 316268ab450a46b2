"""The visual servo ``u = −J# K e`` (eq. 7) with on-line Jacobian estimation."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.estimator import JacobianEstimator
from core.exceptions import InvalidParameterError, NonFiniteError, NumericalError, ShapeError
from core.potentials import (
    JointRangePotential,
    ManipulabilityPotential,
    TorquePotential,
    WeightedPotential,
)
from core.potentials.joint_range import JointRange
from core.pseudo_inverse import (
    _NORMAL_SQUARE,
    DEFAULT_RCOND,
    DEFAULT_SIGMA_MIN,
    _not_positive_definite,
    _weighted_pseudo_inverse,
    _weighted_pseudo_inverse_diag,
    weighted_pseudo_inverse,
)
from core.records import Observation, StepRecord, assemble, check_observation
from core.validation import FloatArray, as_array, frozen, positive_scalar

__all__ = ["NumericalError", "Observation", "ServoController", "StepRecord", "validate_gain"]


_F64 = np.dtype(np.float64)
"""float64 in native byte order (the one dtype object numpy gives such arrays)."""


def validate_gain(gain: float | ArrayLike, m: int) -> FloatArray:
    """Return K as an (m, m) symmetric positive-definite matrix [-].

    A scalar K > 0 becomes ``K·I``.
    """
    if np.ndim(gain) == 0:
        return positive_scalar(gain, "gain") * np.eye(m)  # type: ignore[arg-type]
    K = as_array(gain, "gain", (m, m))
    if not np.allclose(K, K.T):
        raise InvalidParameterError("gain: matrix K must be symmetric")
    if np.linalg.eigvalsh(K).min() <= 0:
        raise InvalidParameterError("gain: matrix K must be positive definite")
    return K


class ServoController:
    """Adaptive visual servo of Ishida, Hosoda and Asada, one ``step`` per period.

    Each step: update Ĵ with the last motion (eq. 3), accumulate torque (eq. 11),
    form Φ (eq. 13), and command ``u = −J# K e`` (eqs. 6–7); with ``feedforward``,
    ``u = J# (−K e + x_d(k+1) − x_d(k))``.

    Args:
        estimator: the Jacobian estimator (holds Ĵ(0), ρ, W).
        gain: K, scalar > 0 or (m, m) positive definite [-].
        alpha: (α1, α2, α3) ≥ 0.
        joint_ranges_deg: per controlled joint (min, max) [deg] or ``None``.
        eps2: ε2 of Φ2 [1/deg²].
        eps3: ε3 of Φ3 [N²·m²·s].
        epsilon: regulariser ε of Φ [-].
        phi2_cap: largest Φ2 weight [1/deg²].
        strict_limits: no joint with a range crosses a limit: a joint whose step would
            cross is stopped at the limit and the task is re-solved with the other
            joints (their Φ-weighted pseudo-inverse); only if that is impossible is
            the whole step scaled down.
        max_step_deg: a command larger than this [deg] is treated as divergence.
        feedforward: add ``J#·(x_d(k+1) − x_d(k))`` to u, so a moving target is tracked
            without the lag of pure feedback (after the feed-forward compensator of Hosoda
            and Asada, docs/METHOD.md §Baselines); needs ``Observation.next_target_px``.
            Off: the paper's law.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        *,
        gain: float | ArrayLike = 0.05,
        alpha: Sequence[float] = (1.0, 0.0, 0.0),
        joint_ranges_deg: Sequence[JointRange] | None = None,
        eps2: float = 1e-3,
        eps3: float = 1e-6,
        epsilon: float = 1e-9,
        phi2_cap: float = 1e6,
        strict_limits: bool = False,
        max_step_deg: float = 90.0,
        feedforward: bool = False,
    ) -> None:
        self.estimator = estimator
        m, n = estimator.shape
        self.m, self.n = m, n
        self._K = validate_gain(gain, m)
        ranges = [None] * n if joint_ranges_deg is None else list(joint_ranges_deg)
        if len(ranges) != n:
            raise ShapeError(f"joint_ranges_deg: expected {n} entries, got {len(ranges)}")
        self.manipulability = ManipulabilityPotential()
        self.joint_range = JointRangePotential(ranges, eps2=eps2, cap=phi2_cap)
        self.torque = TorquePotential(n, eps3=eps3)
        self.weighted = WeightedPotential(alpha, epsilon=epsilon)
        self.strict_limits = bool(strict_limits)
        self.max_step_deg = positive_scalar(max_step_deg, "max_step_deg")
        self.feedforward = bool(feedforward)
        # J# of the checked inputs; m > n goes through the public checks (a ShapeError)
        self._pinv = _weighted_pseudo_inverse if m <= n else weighted_pseudo_inverse
        self._eye = np.eye(n)
        # one feature row, Broyden with W = I: the step in Python floats (_step_one_row)
        self._one_row = m == 1 and estimator._plain
        self.reset()

    # --- live parameters ---------------------------------------------------------
    @property
    def gain(self) -> FloatArray:
        """K, shape (m, m) [-] (a copy)."""
        return self._K.copy()

    def set_gain(self, gain: float | ArrayLike) -> None:
        """Change K (validated; the old value is kept on error)."""
        self._K = validate_gain(gain, self.m)

    @property
    def alpha(self) -> FloatArray:
        """(α1, α2, α3) (a copy)."""
        return self.weighted.alpha.copy()

    def set_alpha(self, alpha: Sequence[float] | ArrayLike) -> None:
        """Change (α1, α2, α3) (validated; the old value is kept on error)."""
        self.weighted = self.weighted.with_alpha(alpha)

    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the Φ2 ranges, one per controlled joint [deg]."""
        if len(ranges_deg) != self.n:
            raise ShapeError(f"joint_ranges_deg: expected {self.n} entries, got {len(ranges_deg)}")
        jr = self.joint_range
        self.joint_range = JointRangePotential(ranges_deg, eps2=jr.eps2, cap=jr.cap)

    def replace_last_command(self, u_deg: ArrayLike) -> None:
        """Record that the displacement actually sent differs from the last ``step``'s u.

        E.g. a servo velocity limit clipped it. The next Ĵ update (eq. 3) and Φ2's
        direction rule then use the motion that was commanded, shape (n,) [deg].
        """
        if self._k == 0:
            raise InvalidParameterError("u_deg: no step has been taken yet")
        self._prev_u = as_array(u_deg, "u_deg", (self.n,))

    def reset(self, J0: ArrayLike | None = None) -> None:
        """Restart: Ĵ back to Ĵ(0) (or ``J0``), torque integral and history cleared."""
        self.estimator.reset(J0)
        self.torque.reset()
        self._k = 0
        self._prev_x: FloatArray | None = None
        self._prev_u = np.zeros(self.n)

    # --- the control step --------------------------------------------------------
    def step(self, obs: Observation) -> StepRecord:
        """Run one control period and return the command record.

        Raises:
            ShapeError, NonFiniteError: malformed observation (state unchanged).
            MissingInputError: feed-forward is on and ``obs.next_target_px`` is missing.
            NumericalError: Ĵ or u became non-finite or absurdly large.
            NonFiniteError: a weight of Φ2 or Φ3 is not finite (the matrix named).
        """
        if self._one_row and not self.strict_limits:
            record = self._step_one_row(obs)
            if record is not None:
                return record
        x, xd, theta, tau, period, xd_next = check_observation(
            obs, self.m, self.n, need_next_target=self.feedforward
        )
        # the inputs are checked once, above; the parts below take them as they are
        if self._prev_x is not None:
            J = self.estimator._update(x - self._prev_x, self._prev_u).copy()
        else:
            J = np.array(self.estimator.J)
        if not np.isfinite(J).all():
            raise NumericalError(f"jhat: the Jacobian estimate diverged ({J.tolist()})")
        if self._k > 0:
            self.torque._accumulate(tau, period)
        phi2_w = self.joint_range._weights(theta, self._prev_u)
        phi3_w = self.torque.weights()
        # one cheap test (1 µs): the weights are > 0, so a NaN or inf in either makes their
        # dot product non-finite (an overflow of finite ones is let through below)
        if not math.isfinite(phi2_w @ phi3_w):
            _check_weights(phi2_w, "phi2")
            _check_weights(phi3_w, "phi3")
        eye = self._eye
        phi2, phi3 = eye * phi2_w, eye * phi3_w  # diag(φ): the weights are > 0
        a1, a2, a3 = self.weighted.alpha
        if a1 == 0.0 and self.m <= self.n:
            # Φ = α2 Φ2 + α3 Φ3 + εI is diagonal: the same sums on the diagonal alone
            # (α1 Φ1 adds exact zeros only) and J# without an eigen-decomposition;
            # Φ1 is only reported
            phi1 = self.manipulability._matrix_quick(J)
            phi_w = a2 * phi2_w + a3 * phi3_w + self.weighted.epsilon
            phi = eye * phi_w
            j_pinv = _weighted_pseudo_inverse_diag(J, phi_w)
        else:
            phi1 = self.manipulability._matrix(J)
            phi = self.weighted._matrix(phi1, phi2, phi3)
            j_pinv = self._pinv(J, phi)
        e = x - xd
        v = -(self._K @ e)
        u_ff: FloatArray | None = None
        if xd_next is not None:
            v = v + (xd_next - xd)
            u_ff = frozen(j_pinv @ (xd_next - xd))
        u = j_pinv @ v
        scale = 1.0
        clamped: tuple[int, ...] = ()
        if self.strict_limits:
            u, clamped = self._redistribute(J, phi, theta, v, u)
            scale = self.joint_range.limit_scale(theta, u)
            u = u * scale
        if not np.abs(u).max() <= self.max_step_deg:  # also NaN or inf
            raise NumericalError(
                f"u_deg: command {u.tolist()} is non-finite or exceeds "
                f"max_step_deg={self.max_step_deg}"
            )
        record = assemble(
            StepRecord,
            {
                "k": self._k,
                "x_px": frozen(x),
                "xd_px": frozen(xd),
                "e_px": frozen(e),
                "jhat": frozen(J),
                "phi1": frozen(phi1),
                "phi2": frozen(phi2),
                "phi3": frozen(phi3),
                "phi": frozen(phi),
                "j_pinv": frozen(j_pinv),
                "u_deg": frozen(u.copy()),
                "limit_scale": scale,
                "clamped": clamped,
                "method": "adaptive_wpinv",
                "oracle": False,
                "u_ff_deg": u_ff,
                "u_null_deg": None,
            },
        )
        self._prev_x = x
        self._prev_u = u
        self._k += 1
        return record

    def _step_one_row(self, obs: Observation) -> StepRecord | None:
        """:meth:`step` of one feature row (m = 1, Broyden with W = I, no strict limits)
        in Python floats: the same operations in the same order as the array path (so the
        same numbers up to the last bits of a dot product's summation), without ~60 numpy
        calls on 1 × n arrays; the record's arrays are read-only views of one array.

        None (nothing changed) when the path does not apply: α1 > 0, an observation that
        is not float64 arrays of the right shapes with finite values (the array path
        then names the fault), or a case the closed forms leave to LAPACK (a squared norm
        that under- or overflows); :meth:`step` then takes the array path.
        """
        n = self.n
        a1, a2, a3 = self.weighted.alpha.tolist()
        if a1 != 0.0:
            return None
        fx, fxd, th, ta = obs.features_px, obs.target_px, obs.theta_deg, obs.tau_Nm
        if not (
            type(fx) is type(fxd) is type(th) is type(ta) is np.ndarray
            and fx.dtype is fxd.dtype is th.dtype is ta.dtype is _F64
            and (fx.shape, fxd.shape, th.shape, ta.shape) == ((1,), (1,), (n,), (n,))
        ):
            return None
        x, xd = fx.item(), fxd.item()
        theta, tau = th.tolist(), ta.tolist()
        xn = 0.0
        if self.feedforward:
            nxt = obs.next_target_px
            if type(nxt) is not np.ndarray or nxt.dtype is not _F64 or nxt.shape != (1,):
                return None
            xn = nxt.item()
        isfinite = math.isfinite
        if not (isfinite(x + xd + xn) and all(map(isfinite, theta)) and all(map(isfinite, tau))):
            return None
        period = obs.period_s
        if type(period) is not float or not 0.0 < period < math.inf:
            period = positive_scalar(period, "period_s")
        est = self.estimator
        prev_u = self._prev_u.tolist()
        if self._prev_x is not None:  # eq. (3)
            J = est._update_one_row(x - float(self._prev_x[0]), prev_u)
        else:
            J = est._J[0].tolist()
        torque = self.torque
        integral = torque._integral.tolist()
        k = self._k

        def commit(stage: int) -> None:
            """Leave the state as the array path does at an error of ``stage`` (0: Ĵ
            updated only, 1: and the torque integral) or at the end (1)."""
            est._J[0] = J
            if stage and k > 0:
                torque._integral[:] = integral

        if not all(map(isfinite, J)):
            commit(0)
            raise NumericalError(f"jhat: the Jacobian estimate diverged ({[J]})")
        if k > 0:  # eq. (11), as TorquePotential._accumulate
            integral = [s + t * t * period for s, t in zip(integral, tau, strict=True)]
        phi3_w = torque._weights_list(integral)
        phi2_w = self.joint_range._weights_list(theta, prev_u)
        if not (all(map(isfinite, phi2_w)) and all(map(isfinite, phi3_w))):
            commit(1)
            _check_weights(np.array(phi2_w), "phi2")
            _check_weights(np.array(phi3_w), "phi3")
        eps = self.weighted.epsilon
        phi_w = [a2 * w2 + a3 * w3 + eps for w2, w3 in zip(phi2_w, phi3_w, strict=True)]
        ss = sum(j * j for j in J)  # Φ1 = jᵀj / |j|² (only reported), as _matrix_quick
        if not (_NORMAL_SQUARE[0] < ss < _NORMAL_SQUARE[1] and self.manipulability.rcond < 1.0):
            return None
        phi1 = [a * b / ss for a in J for b in J]
        if min(phi_w) <= 0.0:  # J#: as _weighted_pseudo_inverse_diag, its closed form
            commit(1)
            raise _not_positive_definite(min(phi_w))
        s = [1.0 / math.sqrt(w) for w in phi_w]
        A = [j * si for j, si in zip(J, s, strict=True)]
        aa = sum(a * a for a in A)
        if all(map(isfinite, A)) and not _NORMAL_SQUARE[0] < aa < _NORMAL_SQUARE[1]:
            return None  # the SVD's case
        if not all(map(isfinite, A)):
            commit(1)
            raise NumericalError(f"J: Ĵ·Φ^(-1/2) overflows to {[A]} (J = {[J]})")
        sigma = math.sqrt(aa)
        if not sigma > DEFAULT_RCOND * sigma:
            j_pinv = [0.0] * n
        else:
            if sigma < DEFAULT_SIGMA_MIN:
                d2 = (1.0 - (sigma / DEFAULT_SIGMA_MIN) ** 2) * DEFAULT_SIGMA_MIN**2
                inv = sigma / (sigma**2 + d2)
            else:
                inv = 1.0 / sigma
            j_pinv = [si * ((a / sigma) * inv) for si, a in zip(s, A, strict=True)]
        e = x - xd
        v = -(self._K.item(0) * e)
        if self.feedforward:
            v = v + (xn - xd)
            u_ff = [p * (xn - xd) for p in j_pinv]
        u = [p * v for p in j_pinv]
        commit(1)
        if not all(abs(ui) <= self.max_step_deg for ui in u):  # also NaN or inf
            raise NumericalError(
                f"u_deg: command {u} is non-finite or exceeds max_step_deg={self.max_step_deg}"
            )
        # the record: every array a read-only view of one. diag(w) as eye * w: its
        # off-diagonal 0·w_j are +0.0, since every weight is finite and > 0 here
        nn = n * n
        diags = [0.0] * (3 * nn)
        diags[0 : nn : n + 1] = phi2_w
        diags[nn : 2 * nn : n + 1] = phi3_w
        diags[2 * nn :: n + 1] = phi_w
        flat = [x, xd, e, *J, *phi1, *diags, *j_pinv, *u]
        if self.feedforward:
            flat += u_ff
        buf = np.array(flat)
        buf.setflags(write=False)
        o = 3 + n  # offsets: x, xd, e, J (n), then four n × n matrices, J# (n), u (n)
        mats = buf[o : o + 4 * nn].reshape(4, n, n)
        o += 4 * nn
        u_arr = buf[o + n : o + 2 * n]
        record = assemble(
            StepRecord,
            {
                "k": k,
                "x_px": buf[0:1],
                "xd_px": buf[1:2],
                "e_px": buf[2:3],
                "jhat": buf[3 : 3 + n].reshape(1, n),
                "phi1": mats[0],
                "phi2": mats[1],
                "phi3": mats[2],
                "phi": mats[3],
                "j_pinv": buf[o : o + n].reshape(n, 1),
                "u_deg": u_arr,
                "limit_scale": 1.0,
                "clamped": (),
                "method": "adaptive_wpinv",
                "oracle": False,
                "u_ff_deg": buf[o + 2 * n :] if self.feedforward else None,
                "u_null_deg": None,
            },
        )
        self._prev_x = buf[0:1]
        self._prev_u = u_arr
        self._k += 1
        return record

    def _redistribute(
        self, J: FloatArray, phi: FloatArray, theta: FloatArray, v: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, tuple[int, ...]]:
        """Strict mode: stop joints at their limits and give their task to the others.

        Args:
            J: Ĵ, shape (m, n) [px/deg]; phi: Φ, shape (n, n); theta: angles (n,) [deg];
            v: desired feature change −K e, shape (m,) [px]; u: unconstrained step (n,) [deg].

        Returns:
            The step (n,) [deg] and the indices of the clamped joints.
        """
        u = u.copy()
        clamped: list[int] = []
        for _ in range(self.n):
            over = []
            for i, r in enumerate(self.joint_range.ranges_deg):
                if r is None or i in clamped:
                    continue
                lo, hi = r
                target = theta[i] + u[i]
                if lo <= theta[i] <= hi:
                    if target > hi or target < lo:  # would cross: stop at the limit
                        u[i] = (hi if target > hi else lo) - theta[i]
                        over.append(i)
                elif (theta[i] > hi) == (u[i] > 0) and u[i] != 0.0:
                    u[i] = 0.0  # already beyond a limit and pushing further out: hold
                    over.append(i)
            if not over:
                break
            clamped += over
            free = [i for i in range(self.n) if i not in clamped]
            if len(free) < self.m:
                break
            residual = v - J[:, clamped] @ u[clamped]
            u[free] = weighted_pseudo_inverse(J[:, free], phi[np.ix_(free, free)]) @ residual
        return u, tuple(sorted(clamped))


def _check_weights(phi_w: FloatArray, field: str) -> None:
    """Raise the error of a non-finite Φ2 or Φ3 = diag(``phi_w``) (as its check by
    :meth:`WeightedPotential.matrix`): a NaN weight would otherwise surface as a
    misleading overflow of Ĵ Φ^(-1/2), an infinite one silently lock its joint."""
    if not np.isfinite(phi_w).all():
        raise NonFiniteError(f"{field}: must be finite, got {np.diag(phi_w).tolist()}")
