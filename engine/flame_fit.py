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
in psi for a fixed theta, so Gauss-Newton on (psi, theta) converges in a few iterations; the
psi block of its Jacobian is exact (it differs from S only on jaw-weighted vertices, which
keeps each step cheap) and the theta block comes from central differences. Steps that do not
lower the error are halved. Each frame starts from the previous frame's jaw. The fit reports
per-frame RMS and maximum vertex error. engine/flame_drive.py uses it to drive FLAME heads
with vertex-space models.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .flame import JAW, FlameModel, rest_vertices, rodrigues

_THETA_STEP = 1e-5  # central-difference step for the jaw Jacobian, radians
_MAX_HALVINGS = 12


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
        the joint where the neutral head puts it, as the heads of character/flame_head.py do."""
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
        expressed = self.neutral + np.einsum("vck,tk->tvc", self.expression_dirs, expression)
        joints = self.jaw_joint + expression @ self.jaw_joint_dirs.T
        e = rodrigues(jaw) - np.eye(3)
        posed = expressed + np.einsum("vcp,tp->tvc", self.jaw_pose_dirs, e.reshape(-1, 9))
        turn = self.jaw_frame @ e @ np.linalg.inv(self.jaw_frame)
        return posed + self.jaw_weights[:, None] * np.einsum("tab,tvb->tva", turn, posed - joints[:, None])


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
    """Everything about the basis that stays fixed across frames, precomputed once."""

    def __init__(self, basis: JawExpressionBasis, ridge: float):
        k = basis.n_expression
        self.x0 = basis.neutral
        self.S = basis.expression_dirs
        self.S_flat = self.S.reshape(-1, k)
        self.StS = self.S_flat.T @ self.S_flat
        self.P_jaw = basis.jaw_pose_dirs.reshape(-1, 9)
        self.idx = np.flatnonzero(basis.jaw_weights != 0)  # the only vertices the jaw rotation moves
        self.w = basis.jaw_weights[self.idx, None]
        self.J_base, self.J_expr = basis.jaw_joint, basis.jaw_joint_dirs
        self.frame, self.frame_inv = basis.jaw_frame, np.linalg.inv(basis.jaw_frame)
        self.rows = (self.idx[:, None] * 3 + np.arange(3)).ravel()  # their rows in flat (3V,) vectors
        self.S_idx = self.S[self.idx]
        self.D = self.S_idx - self.J_expr  # (n, 3, K): S_i - dJ_jaw/dpsi
        self.S_idx_flat = self.S_flat[self.rows]
        self.StS_rest = self.StS - self.S_idx_flat.T @ self.S_idx_flat  # S^T S without those rows
        self.ridge = ridge * np.trace(self.StS) / k
        self.k = k

    def expressed(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The unposed mesh with expression psi, and its jaw joint."""
        return self.x0 + (self.S_flat @ psi).reshape(-1, 3), self.J_base + self.J_expr @ psi

    def turn(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R - I (what the correctives see) and E = F (R - I) F^-1 (what skinning applies)."""
        e = rodrigues(theta) - np.eye(3)
        return e, self.frame @ e @ self.frame_inv

    def posed(self, x: np.ndarray, joint: np.ndarray, theta: np.ndarray) -> np.ndarray:
        e, turn = self.turn(theta)
        p = x + (self.P_jaw @ e.ravel()).reshape(-1, 3)
        p[self.idx] += self.w * ((p[self.idx] - joint) @ turn.T)
        return p

    def vertices(self, psi: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.posed(*self.expressed(psi), theta)

    def step(self, psi, theta, residual: np.ndarray) -> np.ndarray:
        """The Gauss-Newton step (d_psi, d_theta) for residual = target - v."""
        _, turn = self.turn(theta)
        # psi Jacobian: S, except on the jaw-weighted rows (m_idx); theta Jacobian g by differences.
        m_idx = (self.S_idx + self.w[:, :, None] * np.einsum("ab,nbk->nak", turn, self.D)).reshape(-1, self.k)
        x, joint = self.expressed(psi)
        g = np.empty((self.x0.size, 3))
        for axis in range(3):
            h = np.zeros(3)
            h[axis] = _THETA_STEP
            g[:, axis] = (self.posed(x, joint, theta + h) - self.posed(x, joint, theta - h)).ravel() / (2 * _THETA_STEP)
        r = residual.ravel()
        r_idx, g_idx = r[self.rows], g[self.rows]
        s_idx = self.S_idx_flat
        hessian = np.empty((self.k + 3, self.k + 3))
        hessian[:self.k, :self.k] = self.StS_rest + m_idx.T @ m_idx + self.ridge * np.eye(self.k)
        hessian[:self.k, self.k:] = self.S_flat.T @ g - s_idx.T @ g_idx + m_idx.T @ g_idx
        hessian[self.k:, :self.k] = hessian[:self.k, self.k:].T
        hessian[self.k:, self.k:] = g.T @ g
        gradient = np.concatenate([self.S_flat.T @ r - s_idx.T @ r_idx + m_idx.T @ r_idx - self.ridge * psi, g.T @ r])
        return np.linalg.lstsq(hessian, gradient, rcond=None)[0]

    def cost(self, target, psi, theta) -> float:
        return float(((target - self.vertices(psi, theta)) ** 2).sum() + self.ridge * psi @ psi)

    def fit_frame(self, target: np.ndarray, theta: np.ndarray, iterations: int, tolerance: float):
        """(psi, theta, iterations used) for one frame's target vertices, starting at jaw `theta`."""
        psi = np.zeros(self.k)
        cost = start_cost = self.cost(target, psi, theta)
        used = 0
        for used in range(1, iterations + 1):
            delta = self.step(psi, theta, target - self.vertices(psi, theta))
            scale = 1.0
            for _ in range(_MAX_HALVINGS):
                new_psi, new_theta = psi + scale * delta[:-3], theta + scale * delta[-3:]
                new_cost = self.cost(target, new_psi, new_theta)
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
    for t in range(n):
        psi, theta, used[t] = problem.fit_frame(targets[t], theta, iterations, tolerance)
        expression[t] = psi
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
