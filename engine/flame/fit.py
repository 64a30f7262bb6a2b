"""From vertex displacements (the paper's representation) to FLAME expression + jaw parameters.

A vertex-space model predicts per-frame displacements of the FLAME mesh from the neutral head
(head pose removed). To drive a FLAME head in Blender (shape keys Exp1..ExpK + the jaw bone)
we fit, per frame, the expression coefficients psi (K) and the jaw rotation theta (3) that
reproduce them in the least-squares sense, with root, neck and eyes at rest:

    v(psi, theta) = p + w * E (p - J(psi)),   p = x0 + S psi + P_jaw vec(R(theta) - I),
    E = F (R(theta) - I) F^-1,                J(psi) = J0 + D_J psi

(x0 the neutral head, S the first K expression directions, P_jaw the jaw's pose correctives,
w the jaw's skinning weights, J the jaw joint). A JawExpressionBasis holds these arrays. From
a FLAME model file (from_flame) F = I and the joint is regressed from the expressed mesh, as
FLAME does; a head read from Blender (bridge/flame_rig.py) has a fixed joint (its bone,
D_J = 0) and F the bone's rest frame, so the basis reproduces that head exactly. v is linear
in psi for a fixed theta, so Gauss-Newton on (psi, theta) converges in a few iterations (4 on
the tests' frames). Its normal equations are formed in the K-dimensional expression space
(_JawExpressionProblem): only the jaw-weighted vertices are visited per iteration, about 10 ms
per frame for FLAME's 5023 vertices and K = 100 on one CPU thread. Steps that do not lower
the error are halved. Each frame starts from the previous frame's jaw. The fit reports
per-frame RMS and maximum vertex error, measured on the vertices the returned (float32)
parameters give. engine/flame/drive.py uses it to drive FLAME heads with vertex-space models.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model import JAW, FlameModel, rest_vertices, rodrigues

_THETA_STEP = 1e-5  # central-difference step for the jaw Jacobian, radians
_MAX_HALVINGS = 12
_CHUNK = 32  # frames whose targets are projected on the basis at once


@dataclass(frozen=True)
class JawExpressionBasis:
    """What moves a FLAME head's face with root, neck and eyes at rest (the module docstring's v)."""

    neutral: np.ndarray  # (V, 3) x0
    expression_dirs: np.ndarray  # (V, 3, K) S
    jaw_pose_dirs: np.ndarray  # (V, 3, 9) P_jaw, on the entries of R - I row-major
    jaw_weights: np.ndarray  # (V,) w
    jaw_joint: np.ndarray  # (3,) J0
    jaw_joint_dirs: np.ndarray  # (3, K) D_J: how expression moves the joint (0 for a rig's fixed bone)
    jaw_frame: np.ndarray = field(default_factory=lambda: np.eye(3))  # (3, 3) F

    @classmethod
    def from_flame(cls, model: FlameModel, n_expression: int = 100, shape=None, *,
                   joints_follow_expression: bool = True) -> "JawExpressionBasis":
        """The basis of a FLAME model with identity `shape`; joints_follow_expression=False keeps
        the joint where the neutral head puts it, as the heads of bridge/flame_head.py do."""
        if not 1 <= n_expression <= model.n_expression:
            raise ValueError(f"fit 1 to {model.n_expression} expression coefficients, not {n_expression}")
        neutral = rest_vertices(model, shape)
        dirs = np.ascontiguousarray(model.expression_dirs[:, :, :n_expression])
        regressor = model.j_regressor[JAW]
        joint_dirs = np.einsum("v,vck->ck", regressor, dirs) if joints_follow_expression else np.zeros((3, n_expression))
        return cls(neutral, dirs, np.ascontiguousarray(model.pose_dirs[:, :, 9 * (JAW - 1):9 * JAW]),
                   model.weights[:, JAW].copy(), regressor @ neutral, joint_dirs)

    @property
    def n_vertices(self) -> int:
        return self.neutral.shape[0]

    @property
    def n_expression(self) -> int:
        return self.expression_dirs.shape[2]

    def vertices(self, expression: np.ndarray, jaw: np.ndarray) -> np.ndarray:
        """(T, K) expression and (T, 3) jaw axis-angle -> (T, V, 3) vertices."""
        expression = np.asarray(expression, np.float64).reshape(-1, self.n_expression)
        jaw = np.asarray(jaw, np.float64).reshape(-1, 3)
        n = len(expression)
        e = rodrigues(jaw) - np.eye(3)
        posed = expression @ self.expression_dirs.reshape(-1, self.n_expression).T
        posed += e.reshape(n, 9) @ self.jaw_pose_dirs.reshape(-1, 9).T
        posed = posed.reshape(n, -1, 3)
        posed += self.neutral
        idx = np.flatnonzero(self.jaw_weights)  # skinning moves only these
        joints = self.jaw_joint + expression @ self.jaw_joint_dirs.T
        turn = self.jaw_frame @ e @ np.linalg.inv(self.jaw_frame)
        posed[:, idx] += self.jaw_weights[idx, None] * ((posed[:, idx] - joints[:, None]) @ turn.transpose(0, 2, 1))
        return posed


@dataclass
class FlameFit:
    """Per-frame fit results; errors are Euclidean vertex distances in the model's units (metres)."""

    expression: np.ndarray  # (T, K) float32
    jaw: np.ndarray  # (T, 3) float32, axis-angle
    rms_error: np.ndarray  # (T,)
    max_error: np.ndarray  # (T,)
    iterations: np.ndarray  # (T,) Gauss-Newton iterations used

    def summary(self) -> str:
        if len(self.rms_error) == 0:
            return "FLAME fit: every frame was known, none needed fitting."
        return (f"FLAME fit of {len(self.rms_error)} frames: RMS vertex error {1000 * self.rms_error.mean():.3f} mm "
                f"(worst frame {1000 * self.rms_error.max():.3f} mm, worst vertex {1000 * self.max_error.max():.3f} mm).")


class _JawExpressionProblem:
    """The least-squares problem in the K-dimensional expression space.

    Off the jaw-weighted vertices v = u = x0 + S psi + P_jaw e (e = vec(R - I)), so every sum
    over the whole mesh is a quadratic form of Gram matrices computed once (S^T S, S^T P, P^T P)
    and of each frame's S^T c, P^T c (c = target - x0); only the n jaw-weighted vertices, where
    skinning adds s = w E (u - J), are visited per iteration. The psi-psi block of the
    Gauss-Newton matrix is S^T S + A(E) + A(E)^T + B(E^T E), linear in the entries of E and E^T E
    with K x K coefficients precomputed once too. The jaw Jacobian is analytic but for dR/dtheta,
    which central differences give from Rodrigues' formula alone.
    """

    def __init__(self, basis: JawExpressionBasis, ridge: float):
        k = basis.n_expression
        self.k = k
        self.S = basis.expression_dirs.reshape(-1, k)
        self.P = basis.jaw_pose_dirs.reshape(-1, 9)
        self.x0 = basis.neutral.ravel()
        self.StS, self.StP, self.PtP = self.S.T @ self.S, self.S.T @ self.P, self.P.T @ self.P
        idx = np.flatnonzero(basis.jaw_weights != 0)  # the only vertices the jaw rotation moves
        self.rows = (idx[:, None] * 3 + np.arange(3)).ravel()  # their rows in flat (3V,) vectors
        self.w = basis.jaw_weights[idx, None]
        self.S_i = basis.expression_dirs[idx]  # (n, 3, K)
        self.P_i = basis.jaw_pose_dirs[idx]  # (n, 3, 9)
        self.x0_i = basis.neutral[idx]
        self.J0, self.Jx = basis.jaw_joint, basis.jaw_joint_dirs
        self.D = self.S_i - self.Jx  # (n, 3, K): S_i - dJ/dpsi
        self.F, self.F_inv = basis.jaw_frame, np.linalg.inv(basis.jaw_frame)
        # A(E) = sum_ab E_ab Q_ab and B(G) = sum_bc G_bc B_bc (tensordot: BLAS over the n vertices).
        self.Q = np.tensordot(self.w[:, :, None] * self.S_i, self.D, axes=(0, 0)).transpose(0, 2, 1, 3).reshape(9, -1)
        self.B = np.tensordot((self.w ** 2)[:, :, None] * self.D, self.D, axes=(0, 0)).transpose(0, 2, 1, 3).reshape(9, -1)
        self.S_i_flat, self.D_flat = self.S_i.reshape(-1, k), self.D.reshape(-1, k)
        self.ridge = ridge * np.trace(self.StS) / k

    def frames(self, targets: np.ndarray) -> list[tuple]:
        """What each frame's target (T, V, 3) contributes: S^T c, P^T c, c.c and c on the jaw
        vertices (one matrix product for all frames: S is read once, not once per frame)."""
        c = targets.reshape(len(targets), -1) - self.x0
        return list(zip(c @ self.S, c @ self.P, np.einsum("tj,tj->t", c, c), c[:, self.rows].reshape(len(c), -1, 3)))

    def _turn(self, theta):
        e = rodrigues(theta) - np.eye(3)
        return e, self.F @ e @ self.F_inv

    def _jaw_part(self, frame, psi, theta):
        """q = c - u and the skinning s on the jaw vertices, with R - I and E."""
        e, turn = self._turn(theta)
        moved = self.S_i @ psi + self.P_i @ e.ravel()
        u_i, q_i = self.x0_i + moved, frame[3] - moved
        s_i = self.w * ((u_i - (self.J0 + self.Jx @ psi)) @ turn.T)
        return e, turn, u_i, q_i, s_i

    def cost(self, frame, psi, theta) -> float:
        stc, ptc, cc, _ = frame
        e, _, _, q_i, s_i = self._jaw_part(frame, psi, theta)
        e = e.ravel()
        whole = cc - 2 * psi @ stc - 2 * e @ ptc + psi @ self.StS @ psi + 2 * psi @ self.StP @ e + e @ self.PtP @ e
        r_i = q_i - s_i
        return float(whole - (q_i * q_i).sum() + (r_i * r_i).sum() + self.ridge * psi @ psi)

    def step(self, frame, psi, theta) -> np.ndarray:
        """The Gauss-Newton step (d_psi, d_theta)."""
        stc, ptc, _, _ = frame
        e, turn, u_i, q_i, s_i = self._jaw_part(frame, psi, theta)
        e = e.ravel()
        r_i = q_i - s_i
        joint = self.J0 + self.Jx @ psi
        d_rot = np.empty((3, 9))  # dvec(R)/dtheta_k
        for axis in range(3):
            h = np.zeros(3)
            h[axis] = _THETA_STEP
            d_rot[axis] = (rodrigues(theta + h) - rodrigues(theta - h)).ravel() / (2 * _THETA_STEP)
        pd_i = np.moveaxis(self.P_i @ d_rot.T, 2, 0)  # (3, n, 3): the correctives' part of g on jaw vertices
        d_turn = self.F @ d_rot.reshape(3, 3, 3) @ self.F_inv
        ds_i = self.w * ((u_i - joint) @ d_turn.transpose(0, 2, 1) + pd_i @ turn.T)
        g_i = (pd_i + ds_i).reshape(3, -1)  # dv/dtheta_k on the jaw vertices (elsewhere P dR_k)
        pd_i = pd_i.reshape(3, -1)

        def m_t(y):  # M_i^T y_j summed over the jaw vertices, for rows y_j of (m, 3n)
            rows = y.reshape(-1, len(self.w), 3)
            return y.reshape(len(rows), -1) @ self.S_i_flat + (self.w * (rows @ turn)).reshape(len(rows), -1) @ self.D_flat

        r_flat, q_flat = r_i.ravel(), q_i.ravel()
        gradient_psi = (stc - self.StS @ psi - self.StP @ e - q_flat @ self.S_i_flat + m_t(r_i)[0]
                        - self.ridge * psi)
        gradient_theta = d_rot @ (ptc - self.StP.T @ psi - self.PtP @ e) - pd_i @ q_flat + g_i @ r_flat
        a = (turn.ravel() @ self.Q).reshape(self.k, self.k)
        hessian = np.empty((self.k + 3, self.k + 3))
        hessian[:self.k, :self.k] = (self.StS + a + a.T + ((turn.T @ turn).ravel() @ self.B).reshape(self.k, self.k)
                                     + self.ridge * np.eye(self.k))
        hessian[:self.k, self.k:] = self.StP @ d_rot.T - self.S_i_flat.T @ pd_i.T + m_t(g_i).T
        hessian[self.k:, :self.k] = hessian[:self.k, self.k:].T
        hessian[self.k:, self.k:] = d_rot @ self.PtP @ d_rot.T - pd_i @ pd_i.T + g_i @ g_i.T
        gradient = np.concatenate([gradient_psi, gradient_theta])
        try:
            return np.linalg.solve(hessian, gradient)
        except np.linalg.LinAlgError:  # a degenerate basis (a zero direction, say): the least-squares step
            return np.linalg.lstsq(hessian, gradient, rcond=None)[0]

    def fit_frame(self, frame: tuple, theta: np.ndarray, iterations: int, tolerance: float):
        """(psi, theta, iterations used) for one frame (from frames()), starting at jaw `theta`."""
        psi = np.zeros(self.k)
        cost = start_cost = self.cost(frame, psi, theta)
        used = 0
        for used in range(1, iterations + 1):
            delta = self.step(frame, psi, theta)
            scale = 1.0
            for _ in range(_MAX_HALVINGS):
                new_psi, new_theta = psi + scale * delta[:-3], theta + scale * delta[-3:]
                new_cost = self.cost(frame, new_psi, new_theta)
                if new_cost <= cost:
                    break
                scale *= 0.5
            else:
                break  # no descent along the step: at the optimum to machine precision
            converged = cost - new_cost <= tolerance * start_cost
            psi, theta, cost = new_psi, new_theta, new_cost
            if converged:
                break
        return psi, theta, used


def _frames_of(displacements: np.ndarray, n_vertices: int) -> np.ndarray:
    d = np.asarray(displacements, np.float64)
    if d.ndim == 2 and d.shape == (n_vertices, 3):
        d = d[None]
    d = d.reshape(d.shape[0], -1) if d.size else d.reshape(d.shape[0], 3 * n_vertices)
    if d.shape[1] != 3 * n_vertices:
        raise ValueError(f"displacements of {d.shape[1]} values per frame do not fit {n_vertices} vertices")
    return d.reshape(-1, n_vertices, 3)


def fit_frames(basis: JawExpressionBasis, displacements: np.ndarray, *, iterations: int = 10,
               ridge: float = 1e-9, tolerance: float = 1e-14):
    """Fit expression and jaw to each frame of `displacements` (from basis.neutral); a generator
    that yields after every frame (callers show progress) and returns the FlameFit.

    displacements: (T, V, 3), (T, 3V) or (V, 3). `ridge` (relative to the basis scale) keeps psi
    bounded when the displacements are far from the FLAME space; a frame stops when an
    iteration lowers its cost by less than `tolerance` times the cost it started with.
    """
    problem = _JawExpressionProblem(basis, ridge)
    targets = basis.neutral + _frames_of(displacements, basis.n_vertices)
    n = targets.shape[0]
    expression, jaw = np.zeros((n, basis.n_expression)), np.zeros((n, 3))
    used = np.zeros(n, np.int64)
    theta = np.zeros(3)
    for start in range(0, n, _CHUNK):
        for t, frame in enumerate(problem.frames(targets[start:start + _CHUNK]), start):
            expression[t], theta, used[t] = problem.fit_frame(frame, theta, iterations, tolerance)
            jaw[t] = theta
            yield t
    # The errors of the parameters as returned (float32), not of their float64 originals.
    expression, jaw = expression.astype(np.float32), jaw.astype(np.float32)
    errors = np.linalg.norm(targets - basis.vertices(expression, jaw), axis=2) if n else np.zeros((0, basis.n_vertices))
    return FlameFit(expression, jaw, np.sqrt((errors ** 2).mean(axis=1)), errors.max(axis=1, initial=0.0), used)


def fit_basis(basis: JawExpressionBasis, displacements: np.ndarray, **options) -> FlameFit:
    """fit_frames run to the end."""
    frames = fit_frames(basis, displacements, **options)
    while True:
        try:
            next(frames)
        except StopIteration as finished:
            return finished.value


def fit_expression_jaw(model: FlameModel, displacements: np.ndarray, n_expression: int = 100, shape=None,
                       **options) -> FlameFit:
    """Fit K = n_expression FLAME expression coefficients and the jaw rotation (joints regressed as
    FLAME does) to displacements from the neutral head of identity `shape` (rest_vertices)."""
    return fit_basis(JawExpressionBasis.from_flame(model, n_expression, shape), displacements, **options)
