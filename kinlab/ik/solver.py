"""Inverse kinematics people actually use: bounded Levenberg–Marquardt on the analytic Jacobian.

Minimises, over poses inside the joint limits,

    E(a) = Σ_k w_k ‖tip_k(a) - x̂_k‖²  +  Σ_k v_k ‖o_k(a) - ô_k‖²  +  λ ‖rad(a - a₀)‖²

(tip positions; optional orientations, a bone's x-axis direction or its whole frame, compared
axis by axis; an optional pull towards the start pose ``a₀``, in radians).

Each iteration takes the damped Gauss–Newton step inside the joint limits: joints at a limit and
pushed outwards are held, a joint the step would carry past its limit stops there and the others
are solved again (an active set; clamping the free step instead bends it away from the descent
direction and stalls against the limits).  A step is kept when E drops; the damping then shrinks
by how well the linear model predicted the drop, capped by E where the model was exact (so that
close to a solution the steps are Gauss–Newton's, converging quadratically) and by a multiple of
‖r‖ otherwise; after a rejected step it grows, ever faster.  The first attempt starts from the
start pose; an attempt that stops making progress short of its targets (a local minimum, or a
target out of reach) gives way to rounds of restarts, tried several at once: half near the best
pose so far, half spread over the limits.
The best pose of a problem never reached is polished to convergence at the end.
:func:`solve_ik_batch` runs the same on many problems at once, vectorised over the batch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from .._frames import engine, tip_items
from .._validate import as_array, as_index_array
from ..errors import KinlabTypeError, KinlabValueError, ShapeError
from ..rig import Rig
from ..skeleton import Skeleton

__all__ = ["IKResult", "solve_ik", "solve_ik_batch"]

Callback = Callable[[int, np.ndarray, "float | np.ndarray"], object]

_TAU = 0.1  # first damping, relative to the largest diagonal entry of JᵀJ
_MU_MIN = 1e-12  # least damping, relative to the same (keeps the systems well posed)
_MU_MAX = 1e20  # stalled: the damping grew so large (relative) that no step lowers E
_MAX_TURN = 0.7  # radians: a step is scaled down so that no joint turns more than this
_FTOL = 1e-12  # stalled: an accepted step lowered E by less than this fraction of E
_DOWN = 0.1  # least factor on the damping after a step the model predicted well
_GOOD = 0.75  # gain ratio from which the model counts as good (see _iterate)
_EXACT = 0.99  # gain ratio from which the linear model counts as exact (see _iterate)
_SLOW, _PATIENCE = 0.25, 4  # searching: give up after this many iterations in a row lowering E < 25%
# (a rejected step counts half: the damping is still adapting)
_PASSES = 3  # active-set passes per step
_ROUND = 8  # restarts tried at once (vectorised)
_RESTART_STEP = 1.0  # radians: spread of the restarts around the best pose so far
_REACHED, _STATIONARY, _MAX_ITERS, _MAX_TIME = 0, 1, 2, 3
_REASONS = np.array(["reached", "stationary", "max_iters", "max_time"])


@dataclass
class IKResult:
    """What an IK solve found.  Batched solves add a leading batch axis ``(B, ...)`` to each field.

    angles             (n, 3) pose in degrees, inside the joint limits
    tips               (k, 3) reached tip positions of the constrained bones
    residual           (k,) distance of each tip to its target (rig units)
    orientation_error  (k,) angle in degrees between each reached and wanted orientation, or None
    energy             E at the end (weighted, with the regulariser)
    iterations         LM iterations taken, restarts included (a round of restarts run side by
                       side counts once per iteration)
    converged          True when it stopped "reached" or "stationary"
    reason             why it stopped: "reached" (every target within ``tol``), "stationary" (no
                       feasible step lowers E: the closest feasible pose found, e.g. for a target
                       out of reach), "max_iters" (the best attempt ran out of iterations),
                       "max_time" (out of time: the best pose found so far)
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
    restarts: int = 32,
    max_time: float | None = None,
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
                         the skeleton's current pose (a warm start: while dragging a target, pose
                         the skeleton with the previous answer; repeated solves on one skeleton and
                         set of bones reuse its prepared structure)
    tol                  done once every weighted tip is within ``tol`` of its target (rig units)
                         and every weighted orientation axis within ``tol`` of its goal
    max_iters            iteration cap per attempt
    restarts             further starts at most (fixed pseudo-random poses inside the limits, in
                         rounds of 8 side by side) while the targets are not reached; the best is kept
    max_time             seconds: past this, return the best pose so far (``reason == "max_time"``);
                         checked once per iteration, so the overrun is about one iteration.  Default
                         no limit
    callback             ``callback(iteration, angles (n, 3), energy)`` after every iteration of
                         the first attempt, and once more whenever a restart ends lower
    returns              :class:`IKResult`.  Unreachable targets end at the closest feasible pose
                         found (``reason == "stationary"``, ``residual > 0``), never an exception.
    """
    prob = _Problem(skeleton, targets, bones, weights, orientations, orientation_weights, a0, batched=False)
    report = None if callback is None else (lambda it, a, e: callback(it, a[0], float(e[0])))
    res = _solve(prob, regularization, tol, max_iters, restarts, max_time, report)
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
    restarts: int = 32,
    max_time: float | None = None,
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
    return _solve(prob, regularization, tol, max_iters, restarts, max_time, callback)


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
    (radians, in the joint order of ``kinlab._frames.JointStructure``); joints with equal limits
    stay pinned, folded into the chain's fixed offsets.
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

    def pose(self, x: np.ndarray) -> np.ndarray:
        """Free angles (A, nf) radians -> poses (A, n, 3) in degrees, inside the limits (the clip
        takes away the last ulp of the radian round trip)."""
        return np.clip(self.chain.structure.pose(self.theta(x)).reshape(-1, self.n, 3), *self.limits)

    def theta(self, x: np.ndarray) -> np.ndarray:
        """Free angles (A, nf) -> all virtual-joint angles (A, 3n), radians."""
        if self.all_free:
            return x
        theta = np.repeat(self.pinned, len(x), axis=0)
        theta[:, self.free_q] = x
        return theta


def _solve(prob: _Problem, regularization, tol, max_iters, restarts, max_time, report) -> IKResult:
    """The first attempt from ``prob.x0``, then rounds of restarts for the problems not yet reached."""
    run = _Settings(
        lam=_number(regularization, "regularization"),
        tol2=_number(tol, "tol") ** 2,
        max_iters=_number(max_iters, "max_iters", whole=True),
        deadline=time.perf_counter() + (np.inf if max_time is None else _number(max_time, "max_time")),
    )
    left = _number(restarts, "restarts", whole=True)
    rows = _Rows.start(prob, run, np.arange(prob.B), prob.x0)
    best = _Best.of(rows)
    run.patience = _PATIENCE
    _levenberg_marquardt(prob, run, rows, best, report)
    rng = np.random.default_rng(0)  # fixed seed: results are reproducible, and batched == one by one
    while left and prob.lo.size and not run.timed_out:
        pending = np.flatnonzero(best.why != _REACHED)
        if not pending.size:
            break
        count = min(left, _ROUND)
        left -= count
        before = best.E.copy()
        nf = prob.lo.size
        starts = _restart_poses(prob, best.x[pending], rng.standard_normal((count, nf)), rng.random((count, nf)))
        rows = _Rows.start(prob, run, np.repeat(pending, count), starts)
        _levenberg_marquardt(prob, run, rows, best, None)
        if report is not None and (best.E < before).any():
            report(int(best.its.max()), prob.pose(best.x), best.E)
    pending = np.flatnonzero(best.why != _REACHED)
    if pending.size and not run.timed_out:  # polish the best poses of the problems not reached
        before = best.E.copy()
        run.patience = None
        _levenberg_marquardt(prob, run, _Rows.start(prob, run, pending, best.x[pending]), best, None)
        if report is not None and (best.E < before).any():
            report(int(best.its.max()), prob.pose(best.x), best.E)
    if run.timed_out:  # what isn't reached stopped for want of time, whatever its best attempt said
        best.why[best.why != _REACHED] = _MAX_TIME
    return _result(prob, best)


@dataclass
class _Settings:
    """How one solve runs: the regulariser, the stopping rules and the clock."""

    lam: float  # λ on Σ (x - ref)², radians
    tol2: float  # reached: every checked item's squared miss below this
    max_iters: int  # per attempt
    deadline: float  # time.perf_counter() at which the solve returns what it has
    timed_out: bool = False
    patience: int | None = None  # give up after this many slow iterations in a row (None: never)


@dataclass
class _Rows:
    """The LM iterates, one row per start: A rows, nf free angles, m items.

    Rows of one problem share its ``owner``; a problem's first attempt is one row, a round of
    restarts several.
    """

    owner: np.ndarray  # (A,) the problem of each row
    target: np.ndarray  # (A, m, 3)
    ref: np.ndarray  # (A, nf) the regulariser's pose (the problem's start)
    x: np.ndarray  # (A, nf) free angles, radians, inside the limits
    F: np.ndarray  # (A, 3n, 4, 4) posed virtual-joint frames at x
    p: np.ndarray  # (A, m, 3) posed items
    r: np.ndarray  # (A, 3m) weighted residuals
    E: np.ndarray  # (A,) energy
    gap: np.ndarray  # (A,) worst squared miss of a checked item
    mu: np.ndarray  # (A,) LM damping, set from the first Jacobian
    nu: np.ndarray  # (A,) growth factor of the damping after a rejected step
    scale: np.ndarray  # (A,) the largest curvature at the start (-1 before the first Jacobian)
    slow: np.ndarray  # (A,) iterations in a row that lowered E by less than _SLOW of it (rejected: ½)
    Jt: np.ndarray  # (A, nf, 3m) transposed Jacobian at x, per radian (kept while steps are rejected)
    moved: np.ndarray  # (A,) rows whose Jt is out of date

    @classmethod
    def start(cls, prob: _Problem, run: _Settings, owner: np.ndarray, x: np.ndarray) -> _Rows:
        target, ref = prob.target[owner], prob.x0[owner]
        A = owner.size
        point = _evaluate(prob, run, x, target, ref)
        Jt = np.empty((A, x.shape[1], point[3].shape[1]))
        return cls(
            owner,
            target,
            ref,
            *point,
            np.zeros(A),
            np.full(A, 2.0),
            np.full(A, -1.0),
            np.zeros(A),
            Jt,
            np.ones(A, bool),
        )

    def take(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep`` (a boolean mask)."""
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name)[keep])

    def accept(self, trial: tuple, ok: np.ndarray) -> None:
        """Move the rows ``ok`` to their trial point (x, F, p, r, E, gap)."""
        names = ("x", "F", "p", "r", "E", "gap")
        if ok.all():
            for name, value in zip(names, trial, strict=True):
                setattr(self, name, value)
            return
        for name, value in zip(names, trial, strict=True):
            getattr(self, name)[ok] = value[ok]


@dataclass
class _Best:
    """Per problem, the lowest-energy pose found so far and why its attempt ended.  (B, ...)"""

    x: np.ndarray
    p: np.ndarray
    E: np.ndarray
    why: np.ndarray  # reason codes
    its: np.ndarray  # LM iterations spent on the problem, all attempts

    @classmethod
    def of(cls, rows: _Rows) -> _Best:
        """The starting points of the first attempt (one row per problem)."""
        B = rows.owner.size
        return cls(rows.x.copy(), rows.p.copy(), rows.E.copy(), np.full(B, _MAX_ITERS), np.zeros(B, dtype=np.int64))

    def fold(self, rows: _Rows, stop: np.ndarray, why: np.ndarray | int) -> None:
        """Keep the rows ``stop`` that end lower than the best so far of their problems (a reached
        row always wins over an unreached best)."""
        why = np.broadcast_to(why, rows.owner.shape)[stop]
        owner, E = rows.owner[stop], rows.E[stop]
        order = np.lexsort((E, why != _REACHED, owner))  # per problem: reached first, then lowest E
        first = np.ones(order.size, dtype=bool)
        first[1:] = owner[order[1:]] != owner[order[:-1]]
        pick = order[first]
        o, w, e = owner[pick], why[pick], E[pick]
        better = (self.why[o] != _REACHED) & ((w == _REACHED) | (e <= self.E[o]))
        idx = np.flatnonzero(stop)[pick[better]]
        o = o[better]
        self.x[o], self.p[o], self.E[o], self.why[o] = rows.x[idx], rows.p[idx], rows.E[idx], why[pick[better]]


def _restart_poses(prob: _Problem, best: np.ndarray, noise: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Starts for a round of restarts: (P, nf) best poses so far -> (P·count, nf), radians.

    Even starts perturb the problem's best pose (by ``noise`` (count, nf) normal, times
    ``_RESTART_STEP``: a nearby basin); odd ones spread over the limits (``u`` (count, nf)
    uniform in [0, 1)), within ±90° of rest (the poses a rig is usually asked for).
    """
    count = noise.shape[0]
    lo, hi = np.maximum(prob.lo, -np.pi / 2), np.minimum(prob.hi, np.pi / 2)
    spread = lo + (hi - lo) * u
    local = best[:, None] + _RESTART_STEP * noise
    starts = np.where((np.arange(count) % 2 == 0)[:, None], local, spread)
    return np.clip(starts, prob.lo, prob.hi).reshape(-1, prob.lo.size)


def _evaluate(prob: _Problem, run: _Settings, x: np.ndarray, target: np.ndarray, ref: np.ndarray) -> tuple:
    """x (A, nf) -> x, frames, items (A, m, 3), weighted residuals (A, 3m), energy (A,), worst
    squared miss of a checked item (A,)."""
    chain = prob.chain
    F = chain.frames(x)
    p = chain.points(F)
    diff = p - target
    r = (diff * prob.sqrt_w[:, None] if prob.weighted else diff).reshape(len(x), -1)
    E = np.einsum("ij,ij->i", r, r)
    if run.lam:
        E += run.lam * np.einsum("ij,ij->i", x - ref, x - ref)
    sq = np.einsum("imc,imc->im", diff, diff)
    gap = (sq if prob.checked is None else sq * prob.checked).max(axis=1)
    return x, F, p, r, E, gap


def _levenberg_marquardt(prob: _Problem, run: _Settings, rows: _Rows, best: _Best, report) -> None:
    """Iterate bounded LM on ``rows`` until each is reached, stalls, or runs out of iterations or
    time; fold the rows into ``best`` as they end (a reached row ends all rows of its problem)."""
    it = 0
    while rows.owner.size:
        stop = rows.gap <= run.tol2
        if stop.any():
            best.fold(rows, stop, _REACHED)
            done = np.zeros(prob.B, dtype=bool)
            done[rows.owner[stop]] = True
            rows.take(~done[rows.owner])
            if not rows.owner.size:
                break
        out_of = _MAX_ITERS if it == run.max_iters else _MAX_TIME if time.perf_counter() > run.deadline else None
        if out_of is not None or prob.lo.size == 0:  # out of iterations or time, or nothing can move
            run.timed_out |= out_of == _MAX_TIME
            best.fold(rows, np.ones(rows.owner.size, dtype=bool), _STATIONARY if out_of is None else out_of)
            break
        it += 1
        busy = np.zeros(prob.B, dtype=bool)
        busy[rows.owner] = True
        best.its += busy
        stalled = _iterate(prob, run, rows)
        if report is not None:
            now = best.x.copy(), best.E.copy()
            now[0][rows.owner], now[1][rows.owner] = rows.x, rows.E
            report(it, prob.pose(now[0]), now[1])
        stalled &= rows.gap > run.tol2  # the reached ones are reported at the top of the loop
        if stalled.any():
            best.fold(rows, stalled, _STATIONARY)
            rows.take(~stalled)


def _iterate(prob: _Problem, run: _Settings, rows: _Rows) -> np.ndarray:
    """One LM iteration on every row: a bounded damped Gauss-Newton step, kept where it lowers E.
    Returns the rows that stalled (no feasible step lowers E, or too little)."""
    moved = rows.moved
    if moved.all():
        rows.Jt = prob.chain.jacobian(rows.F, rows.p).reshape(rows.Jt.shape)
    elif moved.any():
        rows.Jt[moved] = prob.chain.jacobian(rows.F[moved], rows.p[moved]).reshape((-1,) + rows.Jt.shape[1:])
    Jt = rows.Jt
    g = (Jt @ rows.r[..., None])[..., 0]
    if run.lam:
        g += run.lam * (rows.x - rows.ref)
    if rows.scale[0] < 0:  # the first iteration: damping relative to the largest curvature
        rows.scale = np.maximum(np.einsum("ifr,ifr->if", Jt, Jt).max(axis=1), 1e-300)
        rows.mu = np.minimum(_TAU * rows.scale, rows.E)  # close to a solution (a warm start): nearly Gauss-Newton
    x_try = np.minimum(np.maximum(rows.x + _box_step(prob, run, rows, Jt, g), prob.lo), prob.hi)
    delta = x_try - rows.x
    trial = _evaluate(prob, run, x_try, rows.target, rows.ref)
    E, E2 = rows.E, trial[4]
    lin = rows.r + np.einsum("if,ifr->ir", delta, Jt)  # the linear model's residual after the step
    model = np.einsum("ir,ir->i", lin, lin)
    if run.lam:
        model += run.lam * np.einsum("if,if->i", x_try - rows.ref, x_try - rows.ref)
    gain = (E - E2) / np.maximum(E - model, 1e-300)
    accept = E2 < E
    # Nielsen's update: less damping the better the model predicted the drop, ever more after failures.
    down = np.maximum(_DOWN, 1 - (2 * np.clip(gain, 0.0, 1.0) - 1) ** 3)
    # After a success the damping is also capped, to converge fast near a solution: by E where the
    # model predicted the drop almost exactly (Gauss-Newton's quadratic convergence: warm starts),
    # else by 0.1·√(E·scale) (μ ∝ ‖r‖, still superlinear): μ <= E after every success would leave
    # a near-singular valley (a joint at its limit, the others nearly stretched) to a crawl, each
    # success followed by a run of rejected steps that build the damping up again.
    cap = np.where(gain > _EXACT, E2, np.where(gain > _GOOD, 0.1 * np.sqrt(E2 * rows.scale), np.inf))
    rows.mu = np.where(accept, np.minimum(rows.mu * down, cap), rows.mu * rows.nu)
    rows.mu = np.maximum(rows.mu, _MU_MIN * rows.scale)
    rows.nu = np.where(accept, 2.0, 2 * rows.nu)
    stalled = (accept & (E - E2 <= _FTOL * E)) | ~delta.any(axis=1) | (rows.mu > _MU_MAX * rows.scale)
    if run.patience is not None:
        rows.slow = np.where(accept & (E - E2 > _SLOW * E), 0, rows.slow + np.where(accept, 1.0, 0.5))
        stalled |= rows.slow >= run.patience
    rows.accept(trial, accept)
    rows.moved = accept
    return stalled


def _box_step(prob: _Problem, run: _Settings, rows: _Rows, Jt: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The damped Gauss-Newton step inside the limits (A, nf), radians.

    Joints at a limit and pushed outwards are held; a joint the step would carry past a limit
    stops at it and the others are solved again with that move given, a few passes (an active set
    for the step's model).  A step that would turn a joint more than ``_MAX_TURN`` is scaled down.
    """
    x, lo, hi = rows.x, prob.lo, prob.hi
    fixed = np.where(g > 0, x <= lo, x >= hi)
    moved = np.zeros_like(x)  # the fixed joints' steps: 0 for the held ones, to the limit for the stopped
    c = run.lam + rows.mu
    for _ in range(_PASSES):
        delta = moved + _damped_step(Jt, rows.r, fixed, moved, x - rows.ref, c, run.lam)
        x_try = x + delta
        out = ~fixed & ((x_try < lo) | (x_try > hi))
        if not out.any():
            break
        fixed |= out
        moved = np.where(out, np.minimum(np.maximum(x_try, lo), hi) - x, moved)
    big = np.abs(delta).max(axis=1)
    cap = big > _MAX_TURN
    if cap.any():
        delta[cap] *= (_MAX_TURN / big[cap])[:, None]
    return delta


def _damped_step(Jt, r, fixed, moved, dx, c, lam) -> np.ndarray:
    """Minimise ‖r + J·(moved + d)‖² + λ‖dx + d‖² + μ‖d‖² over d on the joints not ``fixed``.

    Jt (A, nf, 3m) transposed Jacobian, r (A, 3m) residuals, fixed (A, nf) joints whose step is
    ``moved`` (A, nf), dx (A, nf) the pose minus the regulariser's, c (A,) λ + μ.  Solves the
    smaller of the nf² and (3m)² systems; returns d (A, nf), 0 on the fixed joints.
    """
    nf, m3 = Jt.shape[1:]
    if fixed.any():
        free = ~fixed
        Jt, dx = Jt * free[..., None], dx * free
        r = r + np.einsum("if,ifr->ir", moved, Jt)  # the residuals once the fixed joints have moved
    if m3 < nf:  # (JᵀJ + cI)⁻¹ Jᵀ = Jᵀ (JJᵀ + cI)⁻¹, with the regulariser's pull split off
        M = np.swapaxes(Jt, 1, 2) @ Jt + c[:, None, None] * np.eye(m3)
        k = lam / c
        if lam:
            r = r - k[:, None] * np.einsum("if,ifr->ir", dx, Jt)
        d = -np.einsum("ifr,ir->if", Jt, np.linalg.solve(M, r[..., None])[..., 0])
        return d - k[:, None] * dx if lam else d
    M = Jt @ np.swapaxes(Jt, 1, 2) + c[:, None, None] * np.eye(nf)
    rhs = np.einsum("ifr,ir->if", Jt, r) + lam * dx
    return -np.linalg.solve(M, rhs[..., None])[..., 0]


def _result(prob: _Problem, best: _Best) -> IKResult:
    k, pts = prob.k, best.p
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
    return IKResult(
        angles=prob.pose(best.x),
        tips=tips,
        residual=residual,
        orientation_error=orientation_error,
        energy=best.E,
        iterations=best.its,
        converged=(best.why == _REACHED) | (best.why == _STATIONARY),
        reason=_REASONS[best.why],
    )
