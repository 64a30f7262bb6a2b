"""From vertex displacements (the paper's representation) to FLAME expression + jaw parameters.

A vertex-space model predicts per-frame displacements of the FLAME mesh from the neutral head
(head pose removed). To drive a FLAME head in Blender (shape keys Exp1..ExpK + the jaw bone)
we fit, per frame, the expression coefficients psi (K) and the jaw rotation theta (3) that
reproduce them in the least-squares sense, with root, neck and eyes at rest:

    v(psi, theta) = p + w * (R(theta) - I)(p - J_jaw(psi)),   p = x0 + S psi + P_jaw vec(R - I)

(x0 the neutral head, S the first K expression directions, P_jaw the jaw's pose correctives,
w the jaw's skinning weights, J_jaw the jaw joint regressed from x0 + S psi: plain FLAME LBS
with only the jaw rotated). v is linear in psi for a fixed theta, so Gauss-Newton on
(psi, theta) converges in a few iterations; the psi block of its Jacobian is exact (it
differs from S only on jaw-weighted vertices, which keeps each step cheap) and the theta block
comes from central differences. Steps that do not lower the error are halved. Each frame
starts from the previous frame's jaw. The fit reports per-frame RMS and maximum vertex error.

Driving a FLAME head with a vertex-space model (issue 6, item 5): generate in vertex space,
then `vertex_motion_to_flame` turns each take into the FLAME layout that the bridge writes as
Exp keys + jaw bone (the neck passes through). The displacements are applied to the head's
neutral (FLAME template + its identity shape), not to the training subject's template. For
regeneration, `flame_to_vertex_constraints` maps what the animator fixed on the FLAME head back
to vertex space: a frame whose FLAME face channels are all known becomes a known vertex frame
(FLAME-decoded displacements); a frame with only some channels keyed cannot be expressed per
vertex and stays free (its keys hold again only where the whole frame is known).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .channels import ChannelLayout
from .flame import JAW, FlameModel, decode, rest_vertices, rodrigues
from .flame_layout import expression_columns, join_face, split_face
from .motion import Constraints, Motion

_THETA_STEP = 1e-5  # central-difference step for the jaw Jacobian, radians
_MAX_HALVINGS = 12


@dataclass
class FlameFit:
    """Per-frame fit results; errors are Euclidean vertex distances in the model's units (metres)."""

    expression: np.ndarray  # (T, K) float32
    jaw: np.ndarray  # (T, 3) float32, axis-angle
    rms_error: np.ndarray  # (T,)
    max_error: np.ndarray  # (T,)
    iterations: np.ndarray  # (T,) Gauss-Newton iterations used

    def summary(self) -> str:
        return (f"FLAME fit of {len(self.rms_error)} frames: RMS vertex error {1000 * self.rms_error.mean():.3f} mm "
                f"(worst frame {1000 * self.rms_error.max():.3f} mm, worst vertex {1000 * self.max_error.max():.3f} mm).")


class _JawExpressionProblem:
    """Everything about the model that stays fixed across frames, precomputed once."""

    def __init__(self, model: FlameModel, n_expression: int, shape, ridge: float):
        if not 1 <= n_expression <= model.n_expression:
            raise ValueError(f"fit 1 to {model.n_expression} expression coefficients, not {n_expression}")
        self.x0 = rest_vertices(model, shape)
        self.S = np.ascontiguousarray(model.expression_dirs[:, :, :n_expression])  # (V, 3, K)
        self.S_flat = self.S.reshape(-1, n_expression)
        self.StS = self.S_flat.T @ self.S_flat
        self.P_jaw = np.ascontiguousarray(model.pose_dirs[:, :, 9 * (JAW - 1):9 * JAW]).reshape(-1, 9)
        jaw_weights = model.weights[:, JAW]
        self.idx = np.flatnonzero(jaw_weights != 0)  # the only vertices the jaw rotation moves
        self.w = jaw_weights[self.idx, None]
        regressor = model.j_regressor[JAW]
        self.J_base = regressor @ self.x0
        self.J_expr = np.einsum("v,vck->ck", regressor, self.S)  # (3, K)
        self.rows = (self.idx[:, None] * 3 + np.arange(3)).ravel()  # their rows in flat (3V,) vectors
        self.S_idx = self.S[self.idx]
        self.D = self.S_idx - self.J_expr  # (n, 3, K): S_i - dJ_jaw/dpsi
        self.S_idx_flat = self.S_flat[self.rows]
        self.StS_rest = self.StS - self.S_idx_flat.T @ self.S_idx_flat  # S^T S without those rows
        self.ridge = ridge * np.trace(self.StS) / n_expression
        self.k = n_expression

    def expressed(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The unposed mesh with expression psi, and its jaw joint."""
        return self.x0 + (self.S_flat @ psi).reshape(-1, 3), self.J_base + self.J_expr @ psi

    def posed(self, x: np.ndarray, joint: np.ndarray, theta: np.ndarray) -> np.ndarray:
        e = rodrigues(theta) - np.eye(3)
        p = x + (self.P_jaw @ e.ravel()).reshape(-1, 3)
        p[self.idx] += self.w * ((p[self.idx] - joint) @ e.T)
        return p

    def vertices(self, psi: np.ndarray, theta: np.ndarray) -> np.ndarray:
        return self.posed(*self.expressed(psi), theta)

    def step(self, psi, theta, residual: np.ndarray) -> np.ndarray:
        """The Gauss-Newton step (d_psi, d_theta) for residual = target - v."""
        e = rodrigues(theta) - np.eye(3)
        # psi Jacobian: S, except on the jaw-weighted rows (m_idx); theta Jacobian g by differences.
        m_idx = (self.S_idx + self.w[:, :, None] * np.einsum("ab,nbk->nak", e, self.D)).reshape(-1, self.k)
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


def _frames_of(displacements: np.ndarray, n_vertices: int) -> np.ndarray:
    d = np.asarray(displacements, np.float64)
    if d.ndim == 2 and d.shape == (n_vertices, 3):
        d = d[None]
    d = d.reshape(d.shape[0], -1)
    if d.shape[1] != 3 * n_vertices:
        raise ValueError(f"displacements of {d.shape[1]} values per frame do not fit {n_vertices} vertices")
    return d.reshape(-1, n_vertices, 3)


def fit_expression_jaw(model: FlameModel, displacements: np.ndarray, n_expression: int = 100, shape=None, *,
                       iterations: int = 10, ridge: float = 1e-9, tolerance: float = 1e-14) -> FlameFit:
    """Fit expression (K = n_expression) and jaw rotation to vertex displacements.

    displacements: (T, V, 3), (T, 3V) or (V, 3), relative to the neutral head of identity
    `shape` (rest_vertices). `ridge` (relative to the basis scale) keeps psi bounded when
    the displacements are far from the FLAME space; a frame stops when an iteration lowers its
    cost by less than `tolerance` times the cost it started with.
    """
    problem = _JawExpressionProblem(model, n_expression, shape, ridge)
    targets = problem.x0 + _frames_of(displacements, model.n_vertices)
    n = targets.shape[0]
    expression, jaw = np.zeros((n, n_expression)), np.zeros((n, 3))
    used = np.zeros(n, np.int64)
    theta = np.zeros(3)
    for t in range(n):
        psi = np.zeros(n_expression)
        cost = start_cost = problem.cost(targets[t], psi, theta)
        for iteration in range(1, iterations + 1):
            used[t] = iteration
            delta = problem.step(psi, theta, targets[t] - problem.vertices(psi, theta))
            scale = 1.0
            for _ in range(_MAX_HALVINGS):
                new_psi, new_theta = psi + scale * delta[:-3], theta + scale * delta[-3:]
                new_cost = problem.cost(targets[t], new_psi, new_theta)
                if new_cost <= cost:
                    break
                scale *= 0.5
            else:
                break  # no descent along the step: at the optimum to machine precision
            converged = cost - new_cost <= tolerance * start_cost
            psi, theta, cost = new_psi, new_theta, new_cost
            if converged:
                break
        expression[t], jaw[t] = psi, theta
    # The errors of the parameters as returned (float32), not of their float64 originals.
    expression, jaw = expression.astype(np.float32), jaw.astype(np.float32)
    fitted = np.stack([problem.vertices(e.astype(np.float64), j.astype(np.float64)) for e, j in zip(expression, jaw)])
    errors = np.linalg.norm(targets - fitted, axis=2)
    return FlameFit(expression, jaw, np.sqrt((errors ** 2).mean(axis=1)), errors.max(axis=1), used)


def vertex_motion_to_flame(motion: Motion, model: FlameModel, layout: ChannelLayout, shape=None,
                           **fit_options) -> tuple[Motion, FlameFit]:
    """A vertex-space motion (face = (T, 3V) displacements) as a motion in the FLAME `layout`.

    The head (neck rotation) is passed through; the face is fitted frame by frame.
    """
    fit = fit_expression_jaw(model, motion.face, len(expression_columns(layout)), shape, **fit_options)
    return Motion(motion.fps, join_face(layout, fit.expression, fit.jaw), motion.head.copy()), fit


def flame_to_vertex_constraints(constraints: Constraints, model: FlameModel, layout: ChannelLayout,
                                shape=None) -> Constraints:
    """FLAME-layout constraints (read from a FLAME head) as constraints of a vertex-space model."""
    n = constraints.n_frames
    known = constraints.face_mask.all(axis=1)
    out = Constraints.empty(n, 3 * model.n_vertices)
    out.head_values[:], out.head_mask[:] = constraints.head_values, constraints.head_mask
    if known.any():
        expression, jaw = split_face(layout, constraints.face_values[known])
        vertices = decode(model, expression, jaw=jaw, shape=shape)
        out.face_values[known] = (vertices - rest_vertices(model, shape)).reshape(int(known.sum()), -1)
        out.face_mask[known] = True
    return out
