"""Inverse kinematics people actually use: bounded Levenberg–Marquardt on the analytic Jacobian.

Minimises, over poses inside the joint limits,

    E(a) = Σ_k w_k ‖tip_k(a) - x̂_k‖²  +  Σ_k v_k ‖o_k(a) - ô_k‖²  +  λ ‖rad(a - a₀)‖²

(tip positions; optional orientations, a bone's x-axis direction or its whole frame, compared
axis by axis; an optional posture term towards the start pose ``a₀``, in radians).  The unknowns
are the joints that can move (different limits) and move some effector: every other joint keeps
its start angle.

Each iteration takes the damped Gauss–Newton step inside the joint limits: joints at a limit and
pushed outwards are held, a joint the step would carry past its limit stops there and the others
are solved again without it (an active set; clamping the free step instead bends it away from the
descent direction and stalls against the limits).  A step is kept when E drops; the damping then
shrinks by how well the linear model predicted the drop, capped by E where the model was exact (so
that close to a solution the steps are Gauss–Newton's, converging quadratically) and by a multiple
of ‖r‖ otherwise; after a rejected step it grows, ever faster.

A cold solve (no ``a0``: from the skeleton's pose) starts its joints that sit exactly at a limit a
little inside it (a straight limb at its limit is a singular pose, from which the first step often
bends the wrong way), and an attempt that stops making progress short of its targets (a local
minimum, or a target out of reach) gives way to rounds of restarts, tried several at once: half near
the best pose so far, half spread over the limits; the best pose of a problem whose searches all
gave up is then polished to convergence.  A warm solve (``a0`` given: dragging) runs one attempt
from ``a0`` with a weak posture term, so that the pose follows the targets without jumps.
:func:`solve_ik_batch` runs the same on many problems at once, vectorised over the batch.

With numba installed (the ``fast`` extra), the iterations run compiled (:mod:`kinlab.ik._compiled`:
the same steps, summed in loop order), whole attempts per call when no callback or ``max_time``
needs to look between iterations: a solve is then six to seven times faster (see
benchmarks/bench_ik.py), most of what is left being the set-up around the search.  They are
compiled on first use and cached on disk (about 6 s of CPU, once per machine).
``KINLAB_NO_NUMBA=1`` in the environment, read by each solve, keeps to numpy, whose answers agree
to rounding.
"""

from __future__ import annotations

import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike

from .._frames import DEG, engine, tip_items
from .._numba import kernels
from .._validate import as_array, as_index_array, as_number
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
_RESTARTS = 32  # a cold solve's restarts (see solve_ik)
_ROUND = 8  # restarts tried at once (vectorised)
_RESTART_STEP = 1.0  # radians: spread of the restarts around the best pose so far
_INSIDE = 0.1  # a cold start's joint at a limit starts this fraction of its range inside it
_POSTURE = 1e-8  # a warm start's posture weight: λ = _POSTURE · reach² (see _Settings.of)
_HELD = 1e-6  # a joint at a limit holds a stationary pose back if its push is this fraction of L·‖r‖

# Why an attempt ended.  _STATIONARY is told apart into "out of reach" and "at the joint limits" at
# the end; _GAVE_UP (too slow) is polished, so neither of the two is ever returned.
_REACHED, _OUT_OF_REACH, _AT_LIMITS, _MAX_ITERS, _MAX_TIME, _STATIONARY, _GAVE_UP = range(7)
_REASONS = np.array(["reached", "out of reach: closest point", "at the joint limits", "max_iters", "max_time"])


@dataclass
class IKResult:
    """What an IK solve found.  Batched solves add a leading batch axis ``(B, ...)`` to each field.

    angles             (n, 3) pose in degrees, inside the joint limits
    tips               (k, 3) reached tip positions of the constrained bones
    residual           (k,) distance of each tip to its target (rig units)
    orientation_error  (k,) angle in degrees between each reached and wanted orientation, or None
    energy             E at the end (weighted; with the posture term of a given ``regularization``)
    iterations         LM iterations taken, restarts included (a round of restarts run side by
                       side counts once per iteration)
    converged          True when it stopped "reached", "out of reach: closest point" or "at the
                       joint limits" (a pose no feasible step improves)
    reason             why it stopped, a sentence to show as is:
                       "reached": every weighted target within ``tol``;
                       "out of reach: closest point": no step lowers E and no joint limit is in
                       the way: the closest pose found (a target beyond the bones' reach);
                       "at the joint limits": no feasible step lowers E, and joints held at their
                       limits are what stops it: the closest pose the limits allow (also when no
                       joint that moves an effector can move at all);
                       "max_iters": the best attempt ran out of iterations;
                       "max_time": out of time (``max_time``): the best pose found so far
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
    regularization: float | None = None,
    a0: ArrayLike | None = None,
    tol: float = 1e-6,
    max_iters: int = 100,
    restarts: int | None = None,
    max_time: float | None = None,
    callback: Callback | None = None,
) -> IKResult:
    """Pose ``skeleton`` so that the tips of ``bones`` reach ``targets``, within the joint limits.

    Only the joints that move some effector change; every other joint keeps its start angle.

    skeleton             a Skeleton, or a Rig (then ``bones`` defaults to its ``ik_bones``)
    targets              (k, 3) target tip positions (or the course's flat (3k,))
    bones                (k,) end-effector bone indices; default: the Rig's ``ik_bones``, or for a
                         bare Skeleton its leaf bones (those without children) in index order
    weights              (k,) w_k >= 0 on each tip's squared distance (default 1; 0 = position free)
    orientations         (k, 3) wanted directions of each bone's x-axis (normalised here), or
                         (k, 3, 3) wanted rotations of each bone's frame (canonical to posed)
    orientation_weights  scalar or (k,) v_k >= 0 (0 = that bone's orientation is free)
    a0                   (n, 3) or (3n,) start pose in degrees, clamped into the limits: a warm
                         start (while dragging a target, pass the previous answer).  Default: a
                         cold start from the skeleton's current pose, whose joints sitting exactly
                         at a limit start 10% of their range inside it
    regularization       λ >= 0 on Σ (a - a₀)² in radians, a posture term that prefers poses near
                         the start.  Default: none for a cold start; for a warm start 1e-8 · L², L
                         the summed length of the effectors' bone chains, dropped for a last
                         polish of a pose it keeps from reaching (so it chooses among the poses
                         near the start, and costs no reach)
    tol                  done once every weighted tip is within ``tol`` of its target (rig units)
                         and every weighted orientation axis within ``tol`` of its goal
    max_iters            iteration cap per attempt
    restarts             further starts at most (fixed pseudo-random poses of the joints that move
                         an effector, inside the limits, in rounds of 8 side by side) while the
                         targets are not reached; the best is kept.  Default: 32 for a cold start,
                         0 for a warm one (a restart would make a dragged pose jump)
    max_time             seconds: past this, return the best pose so far (``reason == "max_time"``);
                         checked once per iteration, so the overrun is about one iteration.  Default
                         no limit
    callback             ``callback(iteration, angles (n, 3), energy)`` after every iteration of
                         the first attempt, and once more whenever a restart ends lower
    returns              :class:`IKResult`.  Unreachable targets end at the closest feasible pose
                         found (``reason`` "out of reach: closest point" or "at the joint limits",
                         ``residual > 0``), never an exception.
    """
    prob = _Problem.build(
        skeleton, targets, bones, weights=weights, orientations=orientations,
        orientation_weights=orientation_weights, a0=a0, batched=False,
    )  # fmt: skip
    run = _Settings.of(prob, regularization, tol, max_iters, restarts, max_time)
    report = None if callback is None else (lambda it, a, e: callback(it, a[0], float(e[0])))
    res = _solve(prob, run, report)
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
    regularization: float | None = None,
    a0: ArrayLike | None = None,
    tol: float = 1e-6,
    max_iters: int = 100,
    restarts: int | None = None,
    max_time: float | None = None,
    callback: Callback | None = None,
) -> IKResult:
    """:func:`solve_ik` for B problems on one skeleton at once, vectorised over the batch.

    targets       (B, k, 3) target tips per problem
    orientations  (k, 3) / (k, 3, 3) shared, or (B, k, 3) / (B, k, 3, 3) one per problem (the
                  per-problem reading wins when both fit, i.e. a (3, 3, 3) array with B = k = 3)
    a0            (n, 3) shared start pose or (B, n, 3) one per problem (warm starts); default
                  the skeleton's pose (cold starts)
    callback      ``callback(iteration, angles (B, n, 3), energy (B,))``
    returns       :class:`IKResult` with a leading B axis on every field (``reason`` a (B,) str array)
    Other arguments as :func:`solve_ik`; problem ``i`` gets the answer of
    ``solve_ik(skeleton, targets[i], ...)``: every row of the search takes the same arithmetic
    alone and in a batch, so the two agree to the bit: always with the compiled iterations, and
    with numpy's while a round runs fewer than 48 rows (6 problems' restarts); larger rounds then
    compose the frames level by level, the same products associated otherwise (a few ulps, which a
    search that ends on ``max_iters`` can amplify).
    """
    prob = _Problem.build(
        skeleton, targets, bones, weights=weights, orientations=orientations,
        orientation_weights=orientation_weights, a0=a0, batched=True,
    )  # fmt: skip
    return _solve(prob, _Settings.of(prob, regularization, tol, max_iters, restarts, max_time), callback)


# ----------------------------------------------------------------------------------------------
# The problem: validated inputs, laid out for the solver


_KERNEL_CHAINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # Chain -> its arrays, see below


def _kernel_chain(prob: _Problem) -> tuple:
    """The chain and limits of ``prob`` as the compiled kernels read them (their leading arguments),
    prepared once per chain (the skeleton's engine keeps its recent chains)."""
    chain = prob.chain
    arrays = _KERNEL_CHAINS.get(chain)
    if arrays is None:
        tree = chain.tree
        arrays = _KERNEL_CHAINS[chain] = (
            tree.parent.astype(np.int64), np.where(tree.z_axis, 2, 0).astype(np.int64), tree.A0, tree.A1, tree.A2,
            chain.item_q.astype(np.int64), np.ascontiguousarray(chain.local[..., 0]),
            np.ascontiguousarray(chain.mask[..., 0]), prob.sqrt_w, prob.sqrt_w > 0, prob.lo, prob.hi, prob.dual,
        )  # fmt: skip
    return arrays


def _nonneg(w: np.ndarray, name: str) -> None:
    if (w < 0).any():
        i = int(np.argmax(w < 0))
        raise KinlabValueError(f"{name}[{i}] = {w[i]}; expected weights >= 0")


def _skeleton_and_bones(skeleton: object, bones: ArrayLike | None) -> tuple[Skeleton, np.ndarray]:
    """The skeleton and the validated effector bones (k,), defaults filled in."""
    if isinstance(skeleton, Rig):
        if bones is None:
            if not skeleton.ik_bones:
                raise KinlabValueError("bones: the rig has no ik_bones; pass the end-effector bones explicitly")
            bones = skeleton.ik_bones
        skeleton = skeleton.skeleton
    elif not isinstance(skeleton, Skeleton):
        raise KinlabTypeError(f"skeleton: expected a kinlab Skeleton or Rig, got {type(skeleton).__name__}")
    if bones is None:
        bones = [i for i, kids in enumerate(skeleton.children) if not kids]
    bones = as_index_array(bones, "bones", skeleton.n_bones)
    if bones.size == 0:
        raise KinlabValueError("bones: expected at least one end-effector bone")
    return skeleton, bones


def _targets(targets: ArrayLike, bones: np.ndarray, batched: bool) -> np.ndarray:
    """Target tips as (B, k, 3)."""
    k = bones.size
    if batched:
        return as_array(targets, "targets", (None, k, 3))
    x = as_array(targets, "targets", ("...",))
    if x.shape not in ((k, 3), (3 * k,)):
        raise ShapeError(f"targets: expected shape ({k}, 3) (one per bone in {bones.tolist()}), got {x.shape}")
    return x.reshape(1, k, 3)


@dataclass
class _Items:
    """The residual items ``sqrt(w) · (F_bone · local - target)``: tips are points (local w = 1),
    orientations frame axes (w = 0): e_x for a direction target, e_x, e_y, e_z for a rotation."""

    bone: np.ndarray  # (m,) the bone that carries each item
    local: np.ndarray  # (m, 4) homogeneous canonical point or direction
    w: np.ndarray  # (m,) weight >= 0
    target: np.ndarray  # (B, m, 3)
    orientation: tuple[str, np.ndarray] | None = None  # ("direction", (B, k, 3)) / ("rotation", (B, k, 3, 3))

    @classmethod
    def tips(cls, skeleton: Skeleton, bones: np.ndarray, x: np.ndarray, weights: ArrayLike | None) -> _Items:
        w = np.ones(bones.size)
        if weights is not None:
            w = as_array(weights, "weights", (bones.size,))
            _nonneg(w, "weights")
        return cls(bones, tip_items(skeleton, bones), w, x)

    def add_orientations(self, orientations: ArrayLike, weights: ArrayLike, batched: bool) -> None:
        """Append the frame-axis items of orientation targets (see :func:`solve_ik`)."""
        k, B = self.target.shape[1], self.target.shape[0]
        o = as_array(orientations, "orientations", ("...",))
        v = as_array(weights, "orientation_weights", ("...",))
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
            self.orientation = ("direction", o)
            axes = [(0, o)]
        else:  # rotations: match all three frame axes
            err = np.abs(np.swapaxes(o, -1, -2) @ o - np.eye(3)).max(axis=(-1, -2))
            bad = (err > 1e-6) | (np.linalg.det(o) < 0)
            if bad.any():
                i = np.argwhere(bad)[0][-1]
                raise KinlabValueError(f"orientations[{i}] is not a rotation; expected orthonormal with det +1")
            self.orientation = ("rotation", o)
            axes = [(axis, o[..., :, axis]) for axis in range(3)]
        bones = self.bone[:k]
        self.bone = np.concatenate([self.bone] + [bones] * len(axes))
        self.local = np.concatenate([self.local] + [np.eye(4)[[axis] * k] for axis, _ in axes])
        self.w = np.concatenate([self.w] + [v] * len(axes))
        self.target = np.concatenate([self.target] + [t for _, t in axes], axis=1)


def _start_pose(skeleton: Skeleton, a0: ArrayLike | None, B: int, batched: bool) -> np.ndarray:
    """The start pose(s), stacked: (1, 3n) shared or (B, 3n) one per problem, degrees."""
    n = skeleton.n_bones
    if a0 is None:
        return skeleton.xzx.reshape(1, 3 * n)
    a = as_array(a0, "a0", ("...",))
    if a.size == 3 * n:
        return a.reshape(1, 3 * n)
    if batched and a.shape == (B, n, 3):
        return a.reshape(B, 3 * n)
    want = f"({n}, 3) or ({3 * n},)" + (f" or ({B}, {n}, 3)" if batched else "")
    raise ShapeError(f"a0: expected shape {want}, got {a.shape}")


class _Problem:
    """B problems on one skeleton, as the solver sees them.

    The unknowns ``x`` (A, nf) are the angles (radians) of the virtual joints ``cols`` (in the
    joint order of ``kinlab._frames.JointStructure``) that can move and move some item; the other
    angles stay the start pose's (``start``, degrees).
    """

    def __init__(self, skeleton: Skeleton, bones: np.ndarray, items: _Items, start: np.ndarray, warm: bool) -> None:
        frames = engine(skeleton)
        st = frames.joints
        self.n, self.k, self.B = skeleton.n_bones, bones.size, items.target.shape[0]
        self.bones, self.target, self.orientation, self.warm = bones, items.target, items.orientation, warm
        self.sqrt_w = np.sqrt(items.w)
        self.weighted = bool((self.sqrt_w != 1).any())
        checked = self.sqrt_w > 0  # the items that must be within tol for "reached"
        self.checked = None if checked.all() else checked
        self.chain = frames.chain(items.bone, items.local, True, self.sqrt_w if self.weighted else None)
        self.cols = self.chain.col_q
        self.limits = skeleton.xzx_min, skeleton.xzx_max
        lo, hi = (lim.ravel() for lim in self.limits)
        self.start = np.broadcast_to(np.minimum(np.maximum(start, lo), hi), (self.B, 3 * self.n))  # degrees
        self.angle = st.angle_of_q[self.cols]  # the stacked-pose entry of each unknown
        self.x0 = self.start[:, self.angle] * DEG
        self.lo, self.hi = st.q_lo[self.cols], st.q_hi[self.cols]
        self.dual = 3 * items.bone.size < self.cols.size  # solve the (3m)² systems, not the nf² ones
        self.eye = np.eye(min(3 * items.bone.size, self.cols.size))
        on_chain = st.below[bones].any(axis=0)  # bones whose length can carry an effector
        self.reach = float(skeleton.length[on_chain].sum())
        self.kernel = kernels("ik._compiled")
        if self.kernel is not None:
            self.kernel_chain = _kernel_chain(self)

    @classmethod
    def build(cls, skeleton, targets, bones, *, weights, orientations, orientation_weights, a0, batched) -> _Problem:
        """Validate the public arguments (see :func:`solve_ik`) into a problem."""
        skeleton, bones = _skeleton_and_bones(skeleton, bones)
        x = _targets(targets, bones, batched)
        items = _Items.tips(skeleton, bones, x, weights)
        if orientations is not None:
            items.add_orientations(orientations, orientation_weights, batched)
        start = _start_pose(skeleton, a0, x.shape[0], batched)
        return cls(skeleton, bones, items, start, warm=a0 is not None)

    def pose(self, x: np.ndarray) -> np.ndarray:
        """Unknowns (B, nf) radians -> poses (B, n, 3) in degrees, inside the limits (the clip
        takes away the last ulp of the radian round trip); the other angles are the start's, as given."""
        a = np.array(self.start)
        a[:, self.angle] = x / DEG
        return np.minimum(np.maximum(a.reshape(-1, self.n, 3), self.limits[0]), self.limits[1])


@dataclass
class _Settings:
    """How one solve runs: the posture term, the stopping rules, the restarts and the clock."""

    lam: float  # λ on Σ (x - ref)², radians
    tol2: float  # reached: every checked item's squared miss below this
    max_iters: int  # per attempt
    restarts: int  # further starts at most
    deadline: float  # time.perf_counter() at which the solve returns what it has (inf: none)
    posture: bool = False  # lam is the default posture term of a warm start (see _without_posture)
    timed_out: bool = False
    patience: int | None = None  # give up after this many slow iterations in a row (None: never)

    @classmethod
    def of(cls, prob: _Problem, regularization, tol, max_iters, restarts, max_time) -> _Settings:
        """The public arguments (see :func:`solve_ik`), validated, defaults chosen by the start."""
        posture = regularization is None and prob.warm
        lam = _POSTURE * prob.reach**2 if posture else 0.0 if regularization is None else regularization
        tol = as_number(tol, "tol", minimum=0)
        restarts = (0 if prob.warm else _RESTARTS) if restarts is None else restarts
        return cls(
            lam=as_number(lam, "regularization", minimum=0),
            tol2=tol * tol,
            max_iters=as_number(max_iters, "max_iters", whole=True, minimum=0),
            restarts=as_number(restarts, "restarts", whole=True, minimum=0),
            deadline=time.perf_counter() + (np.inf if max_time is None else as_number(max_time, "max_time", minimum=0)),
            posture=posture,
        )


# ----------------------------------------------------------------------------------------------
# The solve: a first attempt, restarts, a polish


def _solve(prob: _Problem, run: _Settings, report) -> IKResult:
    """The first attempt from the start, then (cold starts) rounds of restarts for the problems not
    yet reached, and a polish of the best poses that need one."""
    rows = _Rows.start(prob, run, np.arange(prob.B), prob.x0)
    best = _Best.of(rows)
    if not prob.warm:
        rows = _inside_the_limits(prob, run, rows, best)
    can_restart = run.restarts and prob.lo.size
    run.patience = _PATIENCE if can_restart else None  # without restarts to follow, never give up
    if rows.owner.size:
        _levenberg_marquardt(prob, run, rows, best, report)
    if can_restart and (best.why != _REACHED).any() and not run.timed_out:
        _restart(prob, run, best, report)
    if not run.timed_out:
        _polish(prob, run, best, report)
    if run.timed_out:  # what isn't reached stopped for want of time, whatever its best attempt said
        best.why[best.why != _REACHED] = _MAX_TIME
    return _result(prob, run, best)


def _polish(prob: _Problem, run: _Settings, best: _Best, report) -> None:
    """Run to convergence (no patience) from the best poses whose searches all gave up; under a
    warm start's default posture term, from the poses where it converged short of the targets,
    without that term (it chose the pose near the start; it must cost no reach)."""
    if run.posture:
        dx = best.x - prob.x0
        best.E -= run.lam * np.einsum("ij,ij->i", dx, dx)  # the energies without the posture term
        run.lam = 0.0
        todo = (best.why == _STATIONARY) | (best.why == _GAVE_UP)  # (one out of iterations or time stays so)
    else:
        todo = best.why == _GAVE_UP
    if todo.any():
        before = best.E.copy()
        run.patience = None
        _levenberg_marquardt(prob, run, _Rows.start(prob, run, np.flatnonzero(todo), best.x[todo]), best, None)
        if report is not None and (best.E < before).any():
            report(int(best.its.max()), prob.pose(best.x), best.E)


def _inside_the_limits(prob: _Problem, run: _Settings, rows: _Rows, best: _Best) -> _Rows:
    """A cold start's rows, their joints that sit exactly at a limit moved ``_INSIDE`` of their range
    inside it (the start itself stays the best pose so far; a start that is already reached ends
    there: no rows are left when all are)."""
    x, lo, hi = rows.at.x, prob.lo, prob.hi
    span = np.where(np.isfinite(hi - lo), hi - lo, 0.0)
    at_lo, at_hi = (x <= lo) & (span > 0), (x >= hi) & (span > 0)
    if not (at_lo.any() or at_hi.any()):
        return rows
    reached = rows.at.gap <= run.tol2
    best.fold(rows, reached, _REACHED)
    if reached.all():
        rows.take(~reached)
        return rows
    todo = ~reached
    inside = np.where(at_lo, lo + _INSIDE * span, np.where(at_hi, hi - _INSIDE * span, x))
    return _Rows.start(prob, run, rows.owner[todo], inside[todo])


def _restart(prob: _Problem, run: _Settings, best: _Best, report) -> None:
    """Rounds of ``_ROUND`` restarts side by side for the problems not reached, while any are left."""
    left = run.restarts
    rng = np.random.default_rng(0)  # fixed seed: results are reproducible, and batched == one by one
    nf = prob.lo.size
    while left and not run.timed_out:
        pending = np.flatnonzero(best.why != _REACHED)
        if not pending.size:
            break
        count = min(left, _ROUND)
        left -= count
        before = best.E.copy()
        starts = _restart_poses(prob, best.x[pending], rng.standard_normal((count, nf)), rng.random((count, nf)))
        rows = _Rows.start(prob, run, np.repeat(pending, count), starts, alone=count == 1)
        _levenberg_marquardt(prob, run, rows, best, None)
        if report is not None and (best.E < before).any():
            report(int(best.its.max()), prob.pose(best.x), best.E)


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


# ----------------------------------------------------------------------------------------------
# Levenberg–Marquardt on rows of starts


@dataclass
class _Point:
    """The rows' poses and what the energy needs there.  A rows, nf unknowns, m items."""

    x: np.ndarray  # (A, nf) unknowns, radians, inside the limits
    F: np.ndarray  # (A, nq, 4, 4) posed joint frames of the chain
    p: np.ndarray  # (A, m, 3) posed items
    r: np.ndarray  # (A, 3m) weighted residuals
    E: np.ndarray  # (A,) energy
    gap: np.ndarray  # (A,) worst squared miss of a checked item

    def take(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep`` (a boolean mask)."""
        for name in _POINT_FIELDS:
            setattr(self, name, getattr(self, name)[keep])

    def move(self, trial: _Point, ok: np.ndarray) -> None:
        """Move the rows ``ok`` to ``trial``'s values (all rows: take its arrays, no copies)."""
        if ok.all():
            for name in _POINT_FIELDS:
                setattr(self, name, getattr(trial, name))
        else:
            for name in _POINT_FIELDS:
                getattr(self, name)[ok] = getattr(trial, name)[ok]


_POINT_FIELDS = tuple(f.name for f in fields(_Point))  # (looked up once: fields() costs µs per call)


def _evaluate(prob: _Problem, run: _Settings, x: np.ndarray, target: np.ndarray, ref: np.ndarray) -> _Point:
    """The rows' point at unknowns ``x`` (A, nf), for targets (A, m, 3) and posture poses ``ref`` (A, nf)."""
    if prob.kernel is not None:
        A, m = x.shape[0], prob.chain.item_q.size
        F, p, r = np.empty((A, x.shape[1], 4, 4)), np.empty((A, m, 3)), np.empty((A, 3 * m))
        E, gap = np.empty(A), np.empty(A)
        prob.kernel.evaluate(*prob.kernel_chain, target, ref, x, F, p, r, E, gap, run.lam)
        return _Point(x, F, p, r, E, gap)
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
    return _Point(x, F, p, r, E, gap)


@dataclass
class _Rows:
    """The LM iterates, one row per start: A rows, nf unknowns, m items.

    Rows of one problem share its ``owner``; a problem's first attempt is one row, a round of
    restarts several.
    """

    owner: np.ndarray  # (A,) the problem of each row
    target: np.ndarray  # (A, m, 3)
    ref: np.ndarray  # (A, nf) the posture term's pose (the problem's start)
    at: _Point  # where the rows are
    mu: np.ndarray  # (A,) LM damping, set from the first Jacobian
    nu: np.ndarray  # (A,) growth factor of the damping after a rejected step
    scale: np.ndarray  # (A,) the largest curvature at the start (-1 before the first Jacobian)
    slow: np.ndarray  # (A,) iterations in a row that lowered E by less than _SLOW of it (rejected: ½)
    Jt: np.ndarray  # (A, nf, 3m) transposed Jacobian at x, per radian (kept while steps are rejected)
    moved: np.ndarray  # (A,) rows whose Jt is out of date
    alone: bool = True  # at most one row per problem (else a round of restarts)

    @classmethod
    def start(cls, prob: _Problem, run: _Settings, owner: np.ndarray, x: np.ndarray, alone: bool = True) -> _Rows:
        """Rows of ``owner`` (A,) problems starting at ``x`` (A, nf); ``alone``: no two rows share a problem."""
        target, ref = prob.target[owner], prob.x0[owner]
        at = _evaluate(prob, run, np.array(x, dtype=float, order="C"), target, ref)  # its own x: moved in place
        A = owner.size
        return cls(
            owner=owner,
            target=target,
            ref=ref,
            at=at,
            mu=np.zeros(A),
            nu=np.full(A, 2.0),
            scale=np.full(A, -1.0),
            slow=np.zeros(A),
            Jt=np.empty((A, x.shape[1], at.r.shape[1])),
            moved=np.ones(A, dtype=bool),
            alone=alone,
        )

    def take(self, keep: np.ndarray) -> None:
        """Keep only the rows ``keep`` (a boolean mask)."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, _Point):
                value.take(keep)
            elif isinstance(value, np.ndarray):
                setattr(self, f.name, value[keep])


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
        at, B = rows.at, rows.owner.size
        return cls(at.x.copy(), at.p.copy(), at.E.copy(), np.full(B, _MAX_ITERS), np.zeros(B, dtype=np.int64))

    def fold(self, rows: _Rows, stop: np.ndarray, why: np.ndarray | int) -> None:
        """Keep the rows ``stop`` that end lower than the best so far of their problems (a reached
        row always wins over an unreached best)."""
        why = np.broadcast_to(why, rows.owner.shape)[stop]
        idx = np.flatnonzero(stop)
        owner, E = rows.owner[idx], rows.at.E[idx]
        if not rows.alone:  # per problem, the one row to keep: a reached one first, then the lowest E
            order = np.lexsort((E, why != _REACHED, owner))
            first = np.ones(order.size, dtype=bool)
            first[1:] = owner[order[1:]] != owner[order[:-1]]
            pick = order[first]
            idx, owner, E, why = idx[pick], owner[pick], E[pick], why[pick]
        better = (self.why[owner] != _REACHED) & ((why == _REACHED) | (E <= self.E[owner]))
        idx, o = idx[better], owner[better]
        self.x[o], self.p[o], self.E[o], self.why[o] = rows.at.x[idx], rows.at.p[idx], rows.at.E[idx], why[better]


def _levenberg_marquardt(prob: _Problem, run: _Settings, rows: _Rows, best: _Best, report) -> None:
    """Iterate bounded LM on ``rows`` until each is reached, stalls, gives up, or runs out of
    iterations or time; fold the rows into ``best`` as they end (a reached row ends all rows of
    its problem)."""
    it = 0
    last = np.zeros(prob.B, dtype=np.int64)  # per problem: the last iteration one of its rows ran
    clock = np.isfinite(run.deadline)
    while True:
        stop = rows.at.gap <= run.tol2
        if stop.any():
            best.fold(rows, stop, _REACHED)
            done = np.zeros(prob.B, dtype=bool)
            done[rows.owner[stop]] = True
            rows.take(~done[rows.owner])
            if not rows.owner.size:
                break
        late = clock and time.perf_counter() > run.deadline
        if it == run.max_iters or late or prob.lo.size == 0:  # out of iterations or time, or nothing can move
            run.timed_out |= late
            why = _MAX_ITERS if it == run.max_iters else _MAX_TIME if late else _STATIONARY
            best.fold(rows, np.ones(rows.owner.size, dtype=bool), why)
            break
        # Without a callback or a clock to look at between iterations, the compiled iteration runs
        # on until a row reaches or ends (what the top of this loop looks for).
        steps, end = _step(prob, run, rows, 1 if report is not None or clock else run.max_iters - it)
        it += steps
        last[rows.owner] = it
        if report is not None:
            now = best.x.copy(), best.E.copy()
            now[0][rows.owner], now[1][rows.owner] = rows.at.x, rows.at.E
            report(it, prob.pose(now[0]), now[1])
        if end is not None:
            end[rows.at.gap <= run.tol2] = 0  # the reached ones are folded at the top of the loop
            ended = end > 0
            if ended.any():
                best.fold(rows, ended, end)
                rows.take(~ended)
                if not rows.owner.size:
                    break
    best.its += last


def _step(prob: _Problem, run: _Settings, rows: _Rows, steps: int) -> tuple[int, np.ndarray | None]:
    """LM iterations on every row: one (numpy, :func:`_iterate`), or compiled, up to ``steps``, until a
    row reaches its targets or ends.  Returns the iterations run and the rows' end codes of the
    last (see :func:`_iterate`)."""
    if prob.kernel is None:
        return 1, _iterate(prob, run, rows)
    at, end = rows.at, np.zeros(rows.owner.size, dtype=np.int64)
    patience = -1.0 if run.patience is None else float(run.patience)
    done = prob.kernel.iterate(
        *prob.kernel_chain, rows.target, rows.ref, at.x, at.F, at.p, at.r, at.E, at.gap,
        rows.mu, rows.nu, rows.scale, rows.slow, rows.Jt, rows.moved, end, run.lam, run.tol2, patience, steps,
    )  # fmt: skip
    return done, end if end.any() else None


def _iterate(prob: _Problem, run: _Settings, rows: _Rows) -> np.ndarray | None:
    """One LM iteration on every row: a bounded damped Gauss-Newton step, kept where it lowers E.
    Returns None when every row goes on, else per row 0 (goes on), _STATIONARY (no feasible step
    lowers E, or too little) or _GAVE_UP (too slow, see ``_Settings.patience``)."""
    at, moved = rows.at, rows.moved
    if moved.all():
        rows.Jt = prob.chain.jacobian(at.F, at.p).reshape(rows.Jt.shape)
    elif moved.any():
        rows.Jt[moved] = prob.chain.jacobian(at.F[moved], at.p[moved]).reshape((-1,) + rows.Jt.shape[1:])
    Jt = rows.Jt
    g = (Jt @ at.r[..., None])[..., 0]
    if run.lam:
        g += run.lam * (at.x - rows.ref)
    if rows.scale[0] < 0:  # the first iteration: damping relative to the largest curvature
        rows.scale = np.maximum(np.einsum("ifr,ifr->if", Jt, Jt).max(axis=1), 1e-300)
        rows.mu = np.minimum(_TAU * rows.scale, at.E)  # close to a solution (a warm start): nearly Gauss-Newton
    x_try = np.minimum(np.maximum(at.x + _box_step(prob, run, rows, g), prob.lo), prob.hi)
    delta = x_try - at.x
    trial = _evaluate(prob, run, x_try, rows.target, rows.ref)
    E, E2 = at.E, trial.E
    lin = at.r + (delta[:, None, :] @ Jt)[:, 0]  # the linear model's residual after the step
    model = np.einsum("ir,ir->i", lin, lin)
    if run.lam:
        model += run.lam * np.einsum("if,if->i", x_try - rows.ref, x_try - rows.ref)
    accept = E2 < E
    end = _adapt(run, rows, E, E2, model, accept, delta)
    at.move(trial, accept)
    rows.moved = accept
    return end


def _adapt(run: _Settings, rows: _Rows, E, E2, model, accept, delta) -> np.ndarray | None:
    """The damping after a trial step from E to E2 (A,) (the linear model predicted ``model``), and
    which rows end: None, or per row 0, _STATIONARY or _GAVE_UP (see :func:`_iterate`)."""
    drop = E - E2
    gain = drop / np.maximum(E - model, 1e-300)
    # Nielsen's update: less damping the better the model predicted the drop, ever more after failures.
    t = 2 * np.minimum(np.maximum(gain, 0.0), 1.0) - 1
    down = np.maximum(_DOWN, 1 - t * t * t)
    # After a success the damping is also capped, to converge fast near a solution: by E where the
    # model predicted the drop almost exactly (Gauss-Newton's quadratic convergence: warm starts),
    # else by 0.1·√(E·scale) (μ ∝ ‖r‖, still superlinear): μ <= E after every success would leave
    # a near-singular valley (a joint at its limit, the others nearly stretched) to a crawl, each
    # success followed by a run of rejected steps that build the damping up again.
    cap = np.where(gain > _EXACT, E2, np.where(gain > _GOOD, 0.1 * np.sqrt(E2 * rows.scale), np.inf))
    mu = np.where(accept, np.minimum(rows.mu * down, cap), rows.mu * rows.nu)
    rows.mu = np.maximum(mu, _MU_MIN * rows.scale)
    rows.nu = np.where(accept, 2.0, 2 * rows.nu)
    stalled = (accept & (drop <= _FTOL * E)) | ~delta.any(axis=1) | (rows.mu > _MU_MAX * rows.scale)
    end = np.where(stalled, _STATIONARY, 0) if stalled.any() else None
    if run.patience is not None:
        rows.slow = np.where(accept & (drop > _SLOW * E), 0.0, rows.slow + np.where(accept, 1.0, 0.5))
        gave_up = rows.slow >= run.patience
        if gave_up.any():
            end = np.where(gave_up & ~stalled, _GAVE_UP, 0 if end is None else end)
    return end


def _box_step(prob: _Problem, run: _Settings, rows: _Rows, g: np.ndarray) -> np.ndarray:
    """The damped Gauss-Newton step inside the limits (A, nf), radians.

    Joints at a limit and pushed outwards are held; a joint the step would carry past a limit
    stops at it and the others are solved again without it, a few passes (an active set for the
    step's model).  The others' step leaves out the residual change of the stopped joints' moves:
    feeding it in (the exact model on that face) reached fewer five-effector targets (98.8% against
    100% of 330 on the benchmark's rigs, seed 6).  A step that would turn a joint more than
    ``_MAX_TURN`` is scaled down.
    """
    x, lo, hi = rows.at.x, prob.lo, prob.hi
    fixed = np.where(g > 0, x <= lo, x >= hi)
    moved = None  # the fixed joints' steps: 0 for the held ones, to the limit for the stopped
    dx = x - rows.ref if run.lam else None
    c = run.lam + rows.mu
    for _ in range(_PASSES):
        delta = _damped_step(prob, rows, fixed if fixed.any() else None, dx, c, run.lam)
        if moved is not None:
            delta += moved
        x_try = x + delta
        out = (x_try < lo) | (x_try > hi)
        out &= ~fixed
        if not out.any():
            break
        fixed |= out
        moved = np.where(out, np.minimum(np.maximum(x_try, lo), hi) - x, 0.0 if moved is None else moved)
    big = np.abs(delta).max(axis=1)
    cap = big > _MAX_TURN
    if cap.any():
        delta[cap] *= (_MAX_TURN / big[cap])[:, None]
    return delta


def _damped_step(prob, rows, fixed, dx, c, lam) -> np.ndarray:
    """Minimise ‖r + J·d‖² + λ‖dx + d‖² + μ‖d‖² over d on the joints not ``fixed``.

    rows.Jt (A, nf, 3m) transposed Jacobian, rows.at.r (A, 3m) residuals, fixed (A, nf) joints
    held out (None: none), dx (A, nf) the pose minus the posture term's (None when λ = 0), c (A,)
    λ + μ.  Solves the smaller of the nf² and (3m)² systems; returns d (A, nf), 0 on the fixed joints.
    """
    Jt, r = rows.Jt, rows.at.r
    if fixed is not None:
        free = ~fixed
        Jt = Jt * free[..., None]
        if lam:
            dx = dx * free
    if prob.dual:  # (JᵀJ + cI)⁻¹ Jᵀ = Jᵀ (JJᵀ + cI)⁻¹, with the posture term's pull split off
        M = np.swapaxes(Jt, 1, 2) @ Jt + c[:, None, None] * prob.eye
        if lam:
            k = lam / c
            r = r - k[:, None] * (dx[:, None, :] @ Jt)[:, 0]
        d = -(Jt @ np.linalg.solve(M, r[..., None]))[..., 0]
        return d - k[:, None] * dx if lam else d
    M = Jt @ np.swapaxes(Jt, 1, 2) + c[:, None, None] * prob.eye
    rhs = (Jt @ r[..., None])[..., 0]
    if lam:
        rhs += lam * dx
    return -np.linalg.solve(M, rhs[..., None])[..., 0]


# ----------------------------------------------------------------------------------------------
# The answer


def _stopped_by_limits(prob: _Problem, run: _Settings, best: _Best, which: np.ndarray) -> np.ndarray:
    """For the stationary problems ``which`` (P,): is a joint held at a limit what stops it?  A
    joint at a limit whose gradient pushes outwards by at least ``_HELD`` of the largest push
    possible, ``reach · ‖r‖``."""
    at = _evaluate(prob, run, best.x[which], prob.target[which], prob.x0[which])
    g = (prob.chain.jacobian(at.F, at.p).reshape(which.size, prob.lo.size, -1) @ at.r[..., None])[..., 0]
    if run.lam:
        g += run.lam * (at.x - prob.x0[which])
    held = np.where(g > 0, at.x <= prob.lo, at.x >= prob.hi)
    push = _HELD * prob.reach * np.sqrt(np.einsum("ij,ij->i", at.r, at.r))
    return (held & (np.abs(g) > push[:, None])).any(axis=1)


def _result(prob: _Problem, run: _Settings, best: _Best) -> IKResult:
    why = best.why
    stationary = np.flatnonzero(why >= _STATIONARY)  # a search that gave up stopped where it stalled
    if stationary.size:
        limited = _stopped_by_limits(prob, run, best, stationary) if prob.lo.size else True
        why[stationary] = np.where(limited, _AT_LIMITS, _OUT_OF_REACH)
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
        converged=why <= _AT_LIMITS,
        reason=_REASONS[why],
    )
