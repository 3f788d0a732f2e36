"""Rapidly exponentially stabilising control Lyapunov functions per task (eqs. 21-27).

For a task of dimension m and relative degree 2 the normal form (eqs. 21-22) is

    eta = [e; e_dot],  eta_dot = F eta + G e_ddot,  F = [[0, I], [0, 0]],  G = [[0], [I]]

(relative degree 1: eta = [e], F = 0, G = I, eq. 23).  P solves the ARE of eq. (24),
F^T P + P F - P G G^T P = -Q.  The RES-CLF of [19] works in the epsilon-scaled coordinates
eta_eps = diag(I/eps, I) eta, i.e. V_eps = eta^T P_eps eta with P_eps = I_eps P I_eps,
and demands the decay

    L_F V_eps + L_G V_eps e_ddot <= -(lambda_min(Q) / lambda_max(P)) / eps * V_eps   (eq. 27)

with L_F V = eta^T (F^T P_eps + P_eps F) eta and L_G V = 2 eta^T P_eps G (eq. 26).  With the
pre-control of eq. (20) the task acceleration is e_ddot = a + mu, where a = z_ddot^des - z_ddot^d
is the (optional) PD part of eq. (16) and mu the auxiliary input; :meth:`TaskClf.constraint`
returns the row of eq. (28) that is linear in mu.  eps = 1 recovers the plain CLF of eq. (27).

Where ``L_G V`` vanishes (eta in the kernel of G^T P_eps) the row of eq. (28) does not depend on
mu.  :meth:`StackClf.mu_independent` decides that numerically: ``|L_G V|`` at or below the
round-off bound of its own evaluation, ``gamma_k |eta| |2 P_eps G| <= gamma_k |2 P_eps G| *
sqrt(V / lambda_min(P_eps))`` (``gamma_k = k u / (1 - k u)``, k = len(eta), u the unit
round-off), is indistinguishable from zero and its direction is noise.  Such a row is a scalar
condition ``0 <= ub`` (:meth:`StackClf.scalar_holds`), never a QP row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def normal_form(dim: int, relative_degree: int) -> tuple[FloatArray, FloatArray]:
    """F, G of eq. (22) (relative degree 2) or eq. (23) (relative degree 1)."""
    if relative_degree == 1:
        return np.zeros((dim, dim)), np.eye(dim)
    if relative_degree == 2:
        F = np.zeros((2 * dim, 2 * dim))
        F[:dim, dim:] = np.eye(dim)
        G = np.vstack((np.zeros((dim, dim)), np.eye(dim)))
        return F, G
    raise ValueError(f"relative degree must be 1 or 2, got {relative_degree}")


@dataclass(frozen=True)
class ClfEvaluation:
    """CLF quantities of one task at one tick.

    Attributes:
        V: V_eps(eta).
        LfV: L_F V_eps (eq. 26).
        LgV: L_G V_eps (m,) (eq. 26).
        rate: decay rate c = lambda_min(Q) / lambda_max(P) / eps [1/s].
        a: PD part of the pre-control, e_ddot = a + mu.
    """

    V: float
    LfV: float
    LgV: FloatArray
    rate: float
    a: FloatArray

    def constraint(self) -> tuple[FloatArray, float]:
        """Row ``(c_row, ub)`` of eq. (28): ``c_row @ mu <= ub``."""
        return self.LgV, -self.rate * self.V - self.LfV - float(self.LgV @ self.a)

    def v_dot(self, mu: FloatArray) -> float:
        """Predicted V_eps_dot for auxiliary input mu (eq. 25)."""
        return self.LfV + float(self.LgV @ (self.a + mu))

    def margin(self, mu: FloatArray) -> float:
        """V_dot + c V; <= 0 means the decay condition of eq. (27) holds."""
        return self.v_dot(mu) + self.rate * self.V


class TaskClf:
    """RES-CLF of one task built once from Q and eps (eq. 24).

    Args:
        dim: task dimension m.
        relative_degree: 1 or 2.
        Q: positive-definite weight of eq. (24): a scalar (times I), a vector (diagonal) or a
            full (k, k) matrix, k = m * relative_degree.
        epsilon: RES-CLF scaling, 0 < eps <= 1 (smaller is faster).
    """

    def __init__(
        self, dim: int, relative_degree: int, Q: float | ArrayLike, epsilon: float = 1.0
    ) -> None:
        if not 0.0 < epsilon <= 1.0:
            raise ValueError(f"epsilon must be in (0, 1], got {epsilon}")
        self.dim = int(dim)
        self.relative_degree = int(relative_degree)
        self.epsilon = float(epsilon)
        F, G = normal_form(self.dim, self.relative_degree)
        k = F.shape[0]
        Qm = np.asarray(Q, dtype=float)
        if Qm.ndim == 0:
            Qm = float(Qm) * np.eye(k)
        elif Qm.ndim == 1:
            if Qm.shape[0] == self.relative_degree and k != Qm.shape[0]:
                Qm = np.repeat(Qm, self.dim)  # [q_pos, q_vel] per block
            Qm = np.diag(Qm)
        if Qm.shape != (k, k) or not np.allclose(Qm, Qm.T):
            raise ValueError(f"Q must be symmetric {k}x{k}, got shape {Qm.shape}")
        q_eigs = np.linalg.eigvalsh(Qm)
        if q_eigs[0] <= 0.0:
            raise ValueError(f"Q must be positive definite, eigenvalues {q_eigs}")
        self.F, self.G, self.Q = F, G, Qm
        # eq. (24) with R = I: F^T P + P F - P G G^T P + Q = 0.
        self.P = scipy.linalg.solve_continuous_are(F, G, Qm, np.eye(self.dim))
        self.P = 0.5 * (self.P + self.P.T)
        scale = np.ones(k)
        if self.relative_degree == 2:
            scale[: self.dim] = 1.0 / self.epsilon
        self.P_eps = scale[:, None] * self.P * scale[None, :]
        self.rate = float(q_eigs[0] / np.linalg.eigvalsh(self.P)[-1] / self.epsilon)
        self._LF = F.T @ self.P_eps + self.P_eps @ F
        self._PG2 = 2.0 * self.P_eps @ G
        # round-off bounds (module docstring) per sqrt(V) and per V: |eta| <= sqrt(V / lam_min)
        u = np.finfo(float).eps / 2.0
        self.gamma_k = k * u / (1.0 - k * u)
        lam_min = float(np.linalg.eigvalsh(self.P_eps)[0])
        self.lgv_noise = self.gamma_k * float(np.linalg.norm(self._PG2, 2)) / math.sqrt(lam_min)
        self.ub_noise = self.gamma_k * (self.rate + float(np.linalg.norm(self._LF, 2)) / lam_min)

    def evaluate(self, eta: FloatArray, a: FloatArray) -> ClfEvaluation:
        """V, L_F V, L_G V (eqs. 25-26) at eta; ``a`` is the PD part of e_ddot."""
        Pe = self.P_eps @ eta
        return ClfEvaluation(
            V=float(eta @ Pe),
            LfV=float(eta @ (self._LF @ eta)),
            LgV=eta @ self._PG2,
            rate=self.rate,
            a=a,
        )

    def min_norm_mu(self, ev: ClfEvaluation) -> FloatArray:
        """Closed-form pointwise min-norm mu of the decay constraint alone (no torque limits)."""
        row, ub = ev.constraint()
        nn = float(row @ row)
        if ub >= 0.0 or nn == 0.0:
            return np.zeros(self.dim)
        return row * (ub / nn)


@dataclass(frozen=True)
class StackClfEvaluation:
    """Every task's CLF at one tick, as arrays (task order).

    Attributes:
        V, LfV, rate: (N,) per task.
        LgV: (m,) the L_G V row entries, task i's on its own mu slice.
        a: (m,) PD part of the pre-control.
        task_of_mu: (m,) task index of each mu component.
    """

    V: FloatArray
    LfV: FloatArray
    LgV: FloatArray
    rate: FloatArray
    a: FloatArray
    task_of_mu: NDArray[np.intp]

    def rows(self) -> tuple[FloatArray, FloatArray]:
        """Rows of eq. (28) for all tasks: ``C (N, m)`` and ``ub (N,)`` with ``C mu <= ub``."""
        n_tasks = self.V.shape[0]
        C = np.zeros((n_tasks, self.LgV.shape[0]))
        C[self.task_of_mu, np.arange(self.LgV.shape[0])] = self.LgV
        return C, self.upper_bounds()

    def upper_bounds(self) -> FloatArray:
        """``ub (N,)`` of eq. (28): ``-c V - L_F V - L_G V a`` per task."""
        lga = np.bincount(self.task_of_mu, self.LgV * self.a, minlength=self.V.shape[0])
        return -self.rate * self.V - self.LfV - lga

    def margins(self, mu: FloatArray) -> FloatArray:
        """Per task V_dot + c V for auxiliary input mu (<= 0: eq. 27 holds)."""
        n_tasks = self.V.shape[0]
        lg = np.bincount(self.task_of_mu, self.LgV * (self.a + mu), minlength=n_tasks)
        return self.LfV + lg + self.rate * self.V

    def task(self, i: int) -> ClfEvaluation:
        """Task ``i``'s evaluation as a :class:`ClfEvaluation`."""
        sel = self.task_of_mu == i
        return ClfEvaluation(
            float(self.V[i]), float(self.LfV[i]), self.LgV[sel], float(self.rate[i]), self.a[sel]
        )


class StackClf:
    """The per-task CLFs of a task stack evaluated in one pass (same numbers as evaluating each
    :class:`TaskClf`, with block-diagonal matrices).

    Args:
        clfs: one CLF per task, in stack order.
    """

    def __init__(self, clfs: list[TaskClf]) -> None:
        self.clfs = list(clfs)
        m = sum(c.dim for c in clfs)
        k = sum(c.dim * c.relative_degree for c in clfs)
        self.P = np.zeros((k, k))
        self.LF = np.zeros((k, k))
        self.PG2 = np.zeros((k, m))
        task_of_eta, task_of_mu, eta_index = [], [], []
        row = col = 0
        for i, c in enumerate(clfs):
            kk = c.dim * c.relative_degree
            self.P[row : row + kk, row : row + kk] = c.P_eps
            self.LF[row : row + kk, row : row + kk] = c._LF
            self.PG2[row : row + kk, col : col + c.dim] = c._PG2
            task_of_eta += [i] * kk
            task_of_mu += [i] * c.dim
            # eta_i = [e_i; e_dot_i] picked from the concatenation [e_aug; e_dot_aug]
            eta_index += list(range(col, col + c.dim))
            if c.relative_degree == 2:
                eta_index += list(range(m + col, m + col + c.dim))
            row += kk
            col += c.dim
        self.task_of_eta = np.array(task_of_eta, dtype=np.intp)
        self.task_of_mu = np.array(task_of_mu, dtype=np.intp)
        self.eta_index = np.array(eta_index, dtype=np.intp)
        self.rates = np.array([c.rate for c in clfs])
        self.lgv_noise = np.array([c.lgv_noise for c in clfs])
        self.ub_noise = np.array([c.ub_noise for c in clfs])
        self.gamma_k = np.array([c.gamma_k for c in clfs])
        self.n_tasks = len(clfs)
        self._P_LF = np.vstack((self.P, self.LF))
        self._task_of_eta2 = np.concatenate((self.task_of_eta, self.task_of_eta + self.n_tasks))
        self._eta_index2 = np.concatenate((self.eta_index, self.eta_index))

    def evaluate(
        self, error: FloatArray, error_dot: FloatArray, a: FloatArray
    ) -> StackClfEvaluation:
        """All tasks' V, L_F V, L_G V from the stacked e, e_dot and PD part ``a``."""
        # [eta; eta] gathered at once: [V; L_F V] in one product and one sum per task (25-26)
        eta2 = np.concatenate((error, error_dot))[self._eta_index2]
        eta = eta2[: self.P.shape[0]]
        both = np.bincount(self._task_of_eta2, eta2 * (self._P_LF @ eta))
        n = self.n_tasks
        return StackClfEvaluation(
            both[:n], both[n:], eta @ self.PG2, self.rates, a, self.task_of_mu
        )

    def mu_independent(self, ev: StackClfEvaluation, lgv_norms: FloatArray) -> NDArray[np.bool_]:
        """Per task: is ``|L_G V|`` (``lgv_norms``) within the round-off of its evaluation, so
        that the row of eq. (28) does not depend on mu (module docstring)?  ``L_G V = 0`` always
        is (V rounded to <= 0 included)."""
        return lgv_norms <= self.lgv_noise * np.sqrt(np.maximum(ev.V, 0.0))

    def scalar_holds(self, ev: StackClfEvaluation, ub: FloatArray) -> NDArray[np.bool_]:
        """Per task: does ``0 <= ub`` hold up to the round-off of ``ub = -c V - L_F V - L_G V a``
        (the decay condition of a mu-independent row)?"""
        lga = np.bincount(ev.task_of_mu, np.abs(ev.LgV * ev.a), minlength=self.n_tasks)
        return ub >= -(self.ub_noise * ev.V + self.gamma_k * lga)
