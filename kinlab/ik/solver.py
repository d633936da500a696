"""Inverse kinematics people actually use: bounded Levenberg–Marquardt on the analytic Jacobian.

Minimises, over poses inside the joint limits,

    E(a) = Σ_k w_k ‖tip_k(a) - x̂_k‖²  +  Σ_k v_k ‖o_k(a) - ô_k‖²  +  λ ‖rad(a - a₀)‖²

(tip positions; optional orientations, a bone's x-axis direction or its whole frame, compared
axis by axis; an optional pull towards the start pose ``a₀``, in radians).  Each iteration
solves the damped Gauss–Newton system on the joints free to move (a joint at a limit and pushed
outwards is held), caps the largest joint turn, clamps the step to the limits and keeps it when
the energy drops (then the damping shrinks; otherwise it grows, ever faster).  A solve that
stalls short of its targets (a local minimum, or a target out of reach) is retried from a few
fixed pseudo-random poses and keeps the best.  :func:`solve_ik_batch` runs the same iteration on
many problems at once, vectorised over the batch; problems drop out of the arrays as they finish.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._frames import engine, tip_items
from .._validate import as_array, as_index_array
from ..errors import KinlabTypeError, KinlabValueError, ShapeError
from ..rig import Rig
from ..skeleton import Skeleton

__all__ = ["IKResult", "solve_ik", "solve_ik_batch"]

Callback = Callable[[int, np.ndarray, "float | np.ndarray"], object]

_TAU = 1.0  # first damping, relative to the largest diagonal entry of JᵀJ
_MAX_TURN = 0.35  # radians: a step is scaled down so that no joint turns more than this
_FTOL = 1e-10  # stalled: an accepted step lowered E by less than this fraction of E
_DOWN = 0.3  # damping factor after an accepted step
_MU_MAX = 1e30  # stalled: the damping grew so large that no step lowers E
_REACHED, _STATIONARY, _MAX_ITERS = 0, 1, 2
_REASONS = np.array(["reached", "stationary", "max_iters"])


@dataclass
class IKResult:
    """What an IK solve found.  Batched solves add a leading batch axis ``(B, ...)`` to each field.

    angles             (n, 3) pose in degrees, inside the joint limits
    tips               (k, 3) reached tip positions of the constrained bones
    residual           (k,) distance of each tip to its target (rig units)
    orientation_error  (k,) angle in degrees between each reached and wanted orientation, or None
    energy             E at the end (weighted, with the regulariser)
    iterations         LM iterations taken, restarts included
    converged          True unless the solver ran out of iterations
    reason             why it stopped: "reached" (every target within ``tol``), "stationary" (no
                       feasible step lowers E: the closest feasible pose found, e.g. for a target
                       out of reach), "max_iters"
    """

    angles: np.ndarray
    tips: np.ndarray
    residual: np.ndarray
    orientation_error: np.ndarray | None
    energy: float | np.ndarray
    iterations: int | np.ndarray
    converged: bool | np.ndarray
    reason: str | np.ndarray


def solve_ik(
    skeleton: Skeleton | Rig,
    targets: ArrayLike,
    bones: ArrayLike | None = None,
    *,
    weights: ArrayLike | None = None,
    orientations: ArrayLike | None = None,
    orientation_weights: ArrayLike = 1.0,
    regularization: float = 0.0,
    a0: ArrayLike | None = None,
    tol: float = 1e-6,
    max_iters: int = 100,
    restarts: int = 2,
    callback: Callback | None = None,
) -> IKResult:
    """Pose ``skeleton`` so that the tips of ``bones`` reach ``targets``, within the joint limits.

    skeleton             a Skeleton, or a Rig (then ``bones`` defaults to its ``ik_bones``)
    targets              (k, 3) target tip positions (or the course's flat (3k,))
    bones                (k,) end-effector bone indices; default: the Rig's ``ik_bones``, or for a
                         bare Skeleton its leaf bones (those without children) in index order
    weights              (k,) w_k >= 0 on each tip's squared distance (default 1; 0 = position free)
    orientations         (k, 3) wanted directions of each bone's x-axis (normalised here), or
                         (k, 3, 3) wanted rotations of each bone's frame (canonical to posed)
    orientation_weights  scalar or (k,) v_k >= 0 (0 = that bone's orientation is free)
    regularization       λ >= 0 on Σ (a - a₀)² in radians: prefer poses near the start
    a0                   (n, 3) or (3n,) start pose in degrees, clamped into the limits; default
                         the skeleton's current pose
    tol                  done once every weighted tip is within ``tol`` of its target (rig units)
                         and every weighted orientation axis within ``tol`` of its goal
    max_iters            iteration cap per attempt
    restarts             further attempts, from fixed pseudo-random poses inside the limits, when
                         one stalls short of the targets; the best attempt is kept
    callback             ``callback(iteration, angles (n, 3), energy)`` after every iteration of
                         the first attempt, and once more whenever a restart ends lower
    returns              :class:`IKResult`.  Unreachable targets end at the closest feasible pose
                         found (``reason == "stationary"``, ``residual > 0``), never an exception.
    """
    prob = _Problem(skeleton, targets, bones, weights, orientations, orientation_weights, a0, batched=False)
    report = None if callback is None else (lambda it, a, e: callback(it, a[0], float(e[0])))
    res = _solve(prob, regularization, tol, max_iters, restarts, report)
    return IKResult(
        angles=res.angles[0],
        tips=res.tips[0],
        residual=res.residual[0],
        orientation_error=None if res.orientation_error is None else res.orientation_error[0],
        energy=float(res.energy[0]),
        iterations=int(res.iterations[0]),
        converged=bool(res.converged[0]),
        reason=str(res.reason[0]),
    )


def solve_ik_batch(
    skeleton: Skeleton | Rig,
    targets: ArrayLike,
    bones: ArrayLike | None = None,
    *,
    weights: ArrayLike | None = None,
    orientations: ArrayLike | None = None,
    orientation_weights: ArrayLike = 1.0,
    regularization: float = 0.0,
    a0: ArrayLike | None = None,
    tol: float = 1e-6,
    max_iters: int = 100,
    restarts: int = 2,
    callback: Callback | None = None,
) -> IKResult:
    """:func:`solve_ik` for B problems on one skeleton at once, vectorised over the batch.

    targets       (B, k, 3) target tips per problem
    orientations  (k, 3) / (k, 3, 3) shared, or (B, k, 3) / (B, k, 3, 3) one per problem (the
                  per-problem reading wins when both fit, i.e. a (3, 3, 3) array with B = k = 3)
    a0            (n, 3) shared start pose or (B, n, 3) one per problem; default the skeleton's pose
    callback      ``callback(iteration, angles (B, n, 3), energy (B,))``
    returns       :class:`IKResult` with a leading B axis on every field (``reason`` a (B,) str array)
    Other arguments as :func:`solve_ik`; problem ``i`` gets the answer of
    ``solve_ik(skeleton, targets[i], ...)`` (to rounding).
    """
    prob = _Problem(skeleton, targets, bones, weights, orientations, orientation_weights, a0, batched=True)
    return _solve(prob, regularization, tol, max_iters, restarts, callback)


def _number(x: object, name: str, *, whole: bool = False) -> float:
    """A finite number >= 0 (a whole one if ``whole``), or a clear error naming ``name``."""
    kinds = (int, np.integer) if whole else (int, float, np.integer, np.floating)
    if isinstance(x, bool) or not isinstance(x, kinds):
        raise KinlabTypeError(f"{name}: expected {'a whole number' if whole else 'a number'} >= 0, got {x!r}")
    if not (np.isfinite(x) and x >= 0):
        raise KinlabValueError(f"{name} = {x}; expected a finite number >= 0")
    return int(x) if whole else float(x)


def _nonneg(w: np.ndarray, name: str) -> None:
    if (w < 0).any():
        i = int(np.argmax(w < 0))
        raise KinlabValueError(f"{name}[{i}] = {w[i]}; expected weights >= 0")


class _Problem:
    """Validated inputs, laid out as residual items ``sqrt(weight) · (F_bone · local - target)``.

    Tips are points (w = 1); orientations are frame axes (w = 0): e_x for a direction target,
    e_x, e_y, e_z for a rotation target.  The solver's unknowns are the free virtual-joint angles
    (radians, see :class:`kinlab.ik.jacobian._Chain`); joints with equal limits stay pinned.
    """

    def __init__(self, skeleton, targets, bones, weights, orientations, orientation_weights, a0, batched):
        if isinstance(skeleton, Rig):
            rig_bones = skeleton.ik_bones
            skeleton = skeleton.skeleton
            if bones is None:
                if not rig_bones:
                    raise KinlabValueError("bones: the rig has no ik_bones; pass the end-effector bones explicitly")
                bones = rig_bones
        elif not isinstance(skeleton, Skeleton):
            raise KinlabTypeError(f"skeleton: expected a kinlab Skeleton or Rig, got {type(skeleton).__name__}")
        n = skeleton.n_bones
        if bones is None:
            bones = [i for i, kids in enumerate(skeleton.children) if not kids]
        bones = as_index_array(bones, "bones", n)
        k = bones.size
        if k == 0:
            raise KinlabValueError("bones: expected at least one end-effector bone")
        if batched:
            x = as_array(targets, "targets", (None, k, 3))
        else:
            x = as_array(targets, "targets", ("...",))
            if x.shape not in ((k, 3), (3 * k,)):
                raise ShapeError(f"targets: expected shape ({k}, 3) (one per bone in {bones.tolist()}), got {x.shape}")
            x = x.reshape(1, k, 3)
        B = x.shape[0]
        w = np.ones(k)
        if weights is not None:
            w = as_array(weights, "weights", (k,))
            _nonneg(w, "weights")

        items = [(tip_items(skeleton, bones), w, x)]  # (local (k, 4), weights (k,), targets (B, k, 3))
        self.orientation = None
        if orientations is not None:
            o = as_array(orientations, "orientations", ("...",))
            v = as_array(orientation_weights, "orientation_weights", ("...",))
            if v.shape not in ((), (k,)):
                raise ShapeError(f"orientation_weights: expected a number or shape ({k},), got {v.shape}")
            v = np.broadcast_to(v, (k,))
            _nonneg(v, "orientation_weights")
            per_problem = batched and o.ndim in (3, 4) and o.shape[:2] == (B, k)
            if not (o.shape[-1:] == (3,) and o.ndim - per_problem in (2, 3) and o.shape[per_problem] == k) or (
                o.ndim - per_problem == 3 and o.shape[-2] != 3
            ):
                want = f"({k}, 3) or ({k}, 3, 3)" + (f", or ({B}, {k}, 3) / ({B}, {k}, 3, 3)" if batched else "")
                raise ShapeError(f"orientations: expected shape {want}, got {o.shape}")
            o = np.broadcast_to(o, (B,) + o.shape[per_problem:])
            if o.ndim == 3:  # x-axis directions
                norm = np.linalg.norm(o, axis=-1)
                if (norm < 1e-12).any():
                    i = np.argwhere(norm < 1e-12)[0][-1]
                    raise KinlabValueError(f"orientations[{i}] is a zero vector; expected a direction")
                o = o / norm[..., None]
                items.append((np.tile([1.0, 0, 0, 0], (k, 1)), v, o))
                self.orientation = ("direction", o)
            else:  # rotations: match all three frame axes
                err = np.abs(np.swapaxes(o, -1, -2) @ o - np.eye(3)).max(axis=(-1, -2))
                bad = (err > 1e-6) | (np.linalg.det(o) < 0)
                if bad.any():
                    i = np.argwhere(bad)[0][-1]
                    raise KinlabValueError(f"orientations[{i}] is not a rotation; expected orthonormal with det +1")
                for axis in range(3):
                    items.append((np.eye(4)[[axis] * k], v, o[..., :, axis]))
                self.orientation = ("rotation", o)
        if len(items) == 1:  # positions only (the common case: skip the concatenations)
            item_bone, local, self.sqrt_w, self.target = bones, items[0][0], np.sqrt(w), x
        else:
            item_bone = np.concatenate([bones] * len(items))
            local = np.concatenate([it[0] for it in items])
            self.sqrt_w = np.sqrt(np.concatenate([it[1] for it in items]))
            self.target = np.concatenate([np.broadcast_to(it[2], (B, k, 3)) for it in items], axis=1)
        checked = self.sqrt_w > 0  # the items that must be within tol for "reached"
        self.checked = None if checked.all() else checked
        self.weighted = bool((self.sqrt_w != 1).any())

        if a0 is None:
            start = skeleton.xzx.reshape(1, 3 * n)
        else:
            a = as_array(a0, "a0", ("...",))
            if a.size == 3 * n:
                start = a.reshape(1, 3 * n)
            elif batched and a.shape == (B, n, 3):
                start = a.reshape(B, 3 * n)
            else:
                want = f"({n}, 3) or ({3 * n},)" + (f" or ({B}, {n}, 3)" if batched else "")
                raise ShapeError(f"a0: expected shape {want}, got {a.shape}")
        lo, hi = skeleton.xzx_min.ravel(), skeleton.xzx_max.ravel()
        st = engine(skeleton).joints
        free_q = st.free_q
        self.chain = engine(skeleton).chain(item_bone, local, True, self.sqrt_w if self.weighted else None)
        theta0 = np.broadcast_to(st.theta(np.clip(start, lo, hi)), (B, 3 * n))
        self.limits = skeleton.xzx_min, skeleton.xzx_max
        self.all_free = free_q.size == 3 * n
        self.free_q = free_q
        self.pinned = theta0[:1].copy()  # pinned joints keep these angles (lo == hi there)
        self.x0 = np.ascontiguousarray(theta0[:, free_q])
        self.lo, self.hi = st.q_lo[free_q], st.q_hi[free_q]
        self.bones, self.n, self.k, self.B = bones, n, k, B

    def theta(self, x: np.ndarray) -> np.ndarray:
        """Free angles (A, nf) -> all virtual-joint angles (A, 3n), radians."""
        if self.all_free:
            return x
        theta = np.repeat(self.pinned, len(x), axis=0)
        theta[:, self.free_q] = x
        return theta


def _solve(prob: _Problem, regularization, tol, max_iters, restarts, report) -> IKResult:
    lam = _number(regularization, "regularization")
    tol = _number(tol, "tol")
    max_iters = _number(max_iters, "max_iters", whole=True)
    restarts = _number(restarts, "restarts", whole=True)
    x, pts, E, its, why = _levenberg_marquardt(prob, prob.x0, prob.target, prob.x0, lam, tol, max_iters, report)
    rng = None
    for _ in range(restarts):
        again = np.flatnonzero(why == _STATIONARY)
        if not again.size:
            break
        if rng is None:  # fixed seed: results are reproducible, and batched == one by one
            rng = np.random.default_rng(0)
            span = np.maximum(prob.lo, -np.pi), np.minimum(prob.hi, np.pi)
        start = np.broadcast_to(rng.uniform(*span), (again.size, prob.lo.size))
        x2, p2, E2, its2, why2 = _levenberg_marquardt(
            prob, start, prob.target[again], prob.x0[again], lam, tol, max_iters, None
        )
        its[again] += its2
        better = E2 < E[again]
        idx = again[better]
        x[idx], pts[idx], E[idx], why[idx] = x2[better], p2[better], E2[better], why2[better]
        if report is not None and idx.size:
            report(int(its.max()), prob.chain.structure.pose(prob.theta(x)).reshape(prob.B, prob.n, 3), E)
    return _result(prob, x, pts, E, its, why)


def _levenberg_marquardt(prob: _Problem, x, target, ref, lam: float, tol: float, max_iters: int, report):
    """Bounded LM on A problems at once: x (A, nf) start angles (radians), target (A, m, 3), ref
    (A, nf) the regulariser's pose.  Returns x, the items' points, E, iterations and reason codes."""
    chain, sw, lo, hi = prob.chain, prob.sqrt_w, prob.lo, prob.hi
    m3, nf = 3 * sw.size, lo.size
    dual = m3 < nf  # solve the smaller of the (3m)² and nf² systems
    eye = np.eye(min(m3, nf))
    tol2 = tol * tol
    weighted, checked = prob.weighted, prob.checked

    def evaluate(x, target):
        F = chain.frames(prob.theta(x))
        p = chain.points(F)
        diff = p - target  # (A, m, 3)
        r = (diff * sw[:, None] if weighted else diff).reshape(len(x), m3)
        E = np.einsum("ij,ij->i", r, r)
        if lam:
            E += lam * np.einsum("ij,ij->i", x - ref, x - ref)
        sq = np.einsum("imc,imc->im", diff, diff)
        gap = (sq if checked is None else sq * checked).max(axis=1)  # worst squared miss
        return [x, F, p, r, E, gap]

    A = len(x)
    out_x, out_p, out_E = np.array(x, dtype=float), np.zeros(target.shape), np.zeros(A)
    out_it, out_why = np.zeros(A, dtype=np.int64), np.full(A, _MAX_ITERS)
    run = np.arange(A)
    state = evaluate(out_x.copy(), target)
    mu = np.full(A, -1.0)  # set from the first Jacobian
    nu = np.full(A, 2.0)
    lin = None  # the linearisation at the current poses, kept while steps are rejected

    def retire(stop, why):
        nonlocal run, target, ref, mu, nu, state, lin
        idx = run[stop]
        out_x[idx], out_p[idx], out_E[idx], out_it[idx], out_why[idx] = (
            state[0][stop],
            state[2][stop],
            state[4][stop],
            it,
            why,
        )
        if stop.all():  # the common end of a single solve: nothing left to carry on
            run = run[:0]
            return
        keep = ~stop
        run, target, ref, mu, nu = run[keep], target[keep], ref[keep], mu[keep], nu[keep]
        state = [s[keep] for s in state]
        lin = None if lin is None else [None if s is None else s[keep] for s in lin]

    it = 0
    while run.size:
        x, F, p, r, E, gap = state
        stop = gap <= tol2
        if it == max_iters or stop.any():
            retire(stop | (it == max_iters), np.where(stop, _REACHED, _MAX_ITERS)[stop | (it == max_iters)])
            if not run.size:
                break
            x, F, p, r, E, gap = state
        if nf == 0:  # every joint is pinned: nothing can move
            retire(np.ones(run.size, dtype=bool), _STATIONARY)
            break
        it += 1
        if lin is None:
            Jt = chain.jacobian(F, p).reshape(len(x), nf, m3)  # per radian, rows weighted
            g = (Jt @ r[..., None])[..., 0]
            if lam:
                g += lam * (x - ref)
            hold = np.where(g > 0, x <= lo, x >= hi)  # at a limit and pushed outwards
            move = None
            gm = g
            if hold.any():
                move = ~hold
                Jt = Jt * move[..., None]
                gm = g * move
            JJ = np.swapaxes(Jt, 1, 2) @ Jt if dual else Jt @ np.swapaxes(Jt, 1, 2)
            lin = [Jt, g, gm, JJ, move]
            if mu[0] < 0:
                mu = _TAU * np.maximum(np.einsum("ifr,ifr->if", Jt, Jt).max(axis=1), 1e-300)
        Jt, g, gm, JJ, move = lin
        c = lam + mu
        M = JJ + c[:, None, None] * eye
        if not dual:
            delta = -np.linalg.solve(M, gm[..., None])[..., 0]
        elif lam:  # (JᵀJ + cI)⁻¹ via the small system, with the regulariser's pull split off
            dm = x - ref if move is None else (x - ref) * move
            rhs = r - (lam / c)[:, None] * (dm[:, None, :] @ Jt)[:, 0]
            delta = -(Jt @ np.linalg.solve(M, rhs[..., None]))[..., 0] - (lam / c)[:, None] * dm
        else:
            delta = -(Jt @ np.linalg.solve(M, r[..., None]))[..., 0]
        big = np.abs(delta).max(axis=1)
        cap = big > _MAX_TURN
        if cap.any():
            delta[cap] *= (_MAX_TURN / big[cap])[:, None]
        x_try = np.minimum(np.maximum(x + delta, lo), hi)
        trial = evaluate(x_try, target)
        E2 = trial[4]
        accept = E2 < E
        # Less damping after a success (Gauss-Newton near a solution), ever more after failures.
        mu = mu * np.where(accept, _DOWN, nu)
        nu = np.where(accept, 2.0, 2 * nu)
        stalled = (accept & (E - E2 <= _FTOL * E)) | (big == 0) | (mu > _MU_MAX)
        if accept.all():
            state, lin = trial, None
        elif accept.any():
            back = ~accept  # usually few: copy their old rows into the trial arrays
            for t, s in zip(trial, state, strict=True):
                t[back] = s[back]
            state = trial
            lin = None
        if report is not None:
            out_x[run], out_E[run] = state[0], state[4]
            report(it, prob.chain.structure.pose(prob.theta(out_x)).reshape(A, prob.n, 3), out_E)
        stalled &= state[5] > tol2  # the reached ones are reported at the top of the loop
        if stalled.any():
            retire(stalled, _STATIONARY)
    return out_x, out_p, out_E, out_it, out_why


def _result(prob: _Problem, x, pts, energy, iterations, why) -> IKResult:
    k = prob.k
    tips = pts[:, :k]
    residual = np.linalg.norm(tips - prob.target[:, :k], axis=-1)
    orientation_error = None
    if prob.orientation is not None:  # the orientation items are the posed frame axes
        kind, o = prob.orientation
        if kind == "direction":
            cos = np.einsum("bkc,bkc->bk", pts[:, k:], o)
        else:
            cos = (np.einsum("bakc,bkca->bk", pts[:, k:].reshape(-1, 3, k, 3), o) - 1) / 2
        orientation_error = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    # Clamp away the last ulp of the radian round trip so that the limits hold exactly.
    angles = np.clip(prob.chain.structure.pose(prob.theta(x)).reshape(-1, prob.n, 3), *prob.limits)
    return IKResult(
        angles=angles,
        tips=tips,
        residual=residual,
        orientation_error=orientation_error,
        energy=energy,
        iterations=iterations,
        converged=why != _MAX_ITERS,
        reason=_REASONS[why],
    )
