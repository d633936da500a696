"""IK: a 10-bone chain of total length 1 with bend limits, 100 reachable targets, from rest; and
five effectors on character-like trees of 15-25 bones with course-like limits, cold and warm.

The targets come from seeds that the solver's tuning did not use (``SEED``; the tuning used 0, 7
and 11), so the figures are not fitted to them."""

from __future__ import annotations

import os
import sys

import numpy as np
from _common import ROOT, Section, Target, fmt_time, now, table

import kinlab as kl

sys.path.insert(0, str(ROOT / "tests"))  # the tests' random rigs (tests/strategies.py)
from strategies import limbed_tree

N_BONES = 10
TWIST, BEND = 180.0, 60.0  # limits in degrees: twists θ1, θ3 in ±180, bend θ2 in ±60
COURSE_RIGS = ROOT.parent / "shared" / "data" / "course-rigs"  # beside the repository, when present
TOL = 1e-4  # success: tip within this of its target (chain length 1) and inside the limits
SEED = 2027  # the target poses' seed (the batch uses SEED + 1)


def chain() -> kl.Skeleton:
    joints = np.column_stack([np.linspace(0, 1, N_BONES + 1), np.zeros((N_BONES + 1, 2))])
    hi = np.tile([TWIST, BEND, TWIST], (N_BONES, 1))
    return kl.Skeleton.from_joints(joints, xzx_min=-hi, xzx_max=hi)


def targets(skel: kl.Skeleton, count: int, seed: int = SEED) -> np.ndarray:
    """Tips of random poses inside the limits: reachable by construction.  (count, 3)"""
    rng = np.random.default_rng(seed)
    poses = rng.uniform(skel.xzx_min, skel.xzx_max, (count, N_BONES, 3))
    return kl.tips(skel, [N_BONES - 1], T=kl.forward_kinematics(skel, poses))[:, 0]


def success(skel: kl.Skeleton, a: np.ndarray, target: np.ndarray) -> bool:
    """Judged by kinlab's FK of the returned angles (degrees), whatever the solver reports."""
    a = np.asarray(a, float).reshape(N_BONES, 3)
    inside = bool(np.all(a >= skel.xzx_min - 1e-9) and np.all(a <= skel.xzx_max + 1e-9))
    tip = kl.transformed_tips(skel.at(a), [N_BONES - 1])
    return inside and float(np.linalg.norm(tip - target)) <= TOL


# --- the solvers, each: target (3,) -> (angles (n, 3) degrees, iterations) ------------------------


def pgd(skel: kl.Skeleton, method: str, max_iters: int):
    def solve(x):
        f, grad_analytic, proj = kl.end_effectors_objective_and_gradient(skel, [N_BONES - 1], x)
        b = [N_BONES - 1]

        def grad_fd(a):
            s = skel.at(a)
            J = kl.kinematics_jacobian(s, b, method="fd")
            return J.T @ (2.0 * (kl.transformed_tips(s, b) - x))

        iters = [0]

        def count(it, z, fz):
            iters[0] = it

        z = kl.projected_gradient_descent(
            f, grad_fd if method == "fd" else grad_analytic, proj, max_iters, np.zeros(3 * N_BONES), callback=count
        )
        return z, iters[0]

    return solve


def kinlab_solve(skel: kl.Skeleton, numpy: bool = False):
    """solve_ik, cold from the rest pose; ``numpy``: on its numpy iteration (``KINLAB_NO_NUMBA=1``,
    which each solve reads), the baseline of the compiled one in the same run."""

    def solve(x):
        before = os.environ.get("KINLAB_NO_NUMBA")
        if numpy:
            os.environ["KINLAB_NO_NUMBA"] = "1"
        try:
            r = kl.solve_ik(skel, x[None], [N_BONES - 1])
        finally:
            if before is None:
                os.environ.pop("KINLAB_NO_NUMBA", None)
            else:
                os.environ["KINLAB_NO_NUMBA"] = before
        return r.angles, r.iterations

    return solve


def scipy_solve(skel: kl.Skeleton):
    from scipy.optimize import least_squares

    b = [N_BONES - 1]
    lo, hi = skel.xzx_min.ravel(), skel.xzx_max.ravel()

    def solve(x):
        res = least_squares(
            lambda a: kl.transformed_tips(skel.at(a), b) - x,
            np.zeros(3 * N_BONES),
            jac=lambda a: kl.kinematics_jacobian(skel.at(a), b),
            bounds=(lo, hi),
            method="trf",
        )
        return res.x, res.nfev

    return solve


def ikpy_solve(skel: kl.Skeleton):
    from ikpy.chain import Chain
    from ikpy.link import OriginLink, URDFLink

    links = [OriginLink()]
    for i in range(N_BONES):
        for k, axis in enumerate([(1, 0, 0), (0, 0, 1), (1, 0, 0)]):  # θ3, θ2, θ1
            t = np.array([1.0 / N_BONES if i > 0 and k == 0 else 0.0, 0, 0])
            lim = np.radians(BEND if k == 1 else TWIST)
            links.append(URDFLink(f"j{i}{k}", t, np.zeros(3), rotation=np.array(axis, float), bounds=(-lim, lim)))
    links.append(URDFLink("tip", np.array([1.0 / N_BONES, 0, 0]), np.zeros(3), joint_type="fixed"))
    c = Chain(links, active_links_mask=[False] + [True] * (3 * N_BONES) + [False])

    def solve(x):
        q = c.inverse_kinematics(target_position=x, initial_position=np.zeros(len(links)))
        return np.degrees(q[1 : 1 + 3 * N_BONES].reshape(N_BONES, 3)[:, ::-1]), None

    return solve


def rtb_solve(skel: kl.Skeleton):
    import roboticstoolbox as rtb

    tw, be = np.radians(TWIST), np.radians(BEND)
    ets = rtb.ETS()
    for _ in range(N_BONES):
        ets = ets * rtb.ET.Rx(qlim=[-tw, tw]) * rtb.ET.Rz(qlim=[-be, be]) * rtb.ET.Rx(qlim=[-tw, tw])
        ets = ets * rtb.ET.tx(1.0 / N_BONES)
    mask = np.array([1.0, 1, 1, 0, 0, 0])

    def solve(x):
        Tep = np.eye(4)
        Tep[:3, 3] = x
        sol = ets.ik_LM(Tep, q0=np.zeros(3 * N_BONES), mask=mask, joint_limits=True, tol=1e-12)
        q = np.asarray(sol.q, float)
        return np.degrees(q.reshape(N_BONES, 3)[:, ::-1]), int(sol.iterations)

    return solve


def run(quick: bool = False) -> Section:
    """The chain and the five-effector trees, one section with both tables and all targets."""
    chain_sec, trees = run_chain(quick), run_trees(quick)
    body = [f"### {chain_sec.title}", *chain_sec.body, f"### {trees.title}", *trees.body]
    return Section("Inverse kinematics", body, chain_sec.targets + trees.targets)


def run_chain(quick: bool) -> Section:
    skel = chain()
    count = 20 if quick else 100
    X = targets(skel, count)
    sec = Section(f"Inverse kinematics: {N_BONES}-bone chain, {count} targets" + (" (quick)" if quick else ""))
    pgd_iters = 200
    methods = {
        f"textbook PGD, FD Jacobian ({pgd_iters} iterations max)": lambda: pgd(skel, "fd", pgd_iters),
        f"textbook PGD, analytic Jacobian ({pgd_iters} iterations max)": lambda: pgd(skel, "analytic", pgd_iters),
        "kinlab solve_ik": lambda: kinlab_solve(skel),
        "kinlab solve_ik, numpy iteration (KINLAB_NO_NUMBA=1)": lambda: kinlab_solve(skel, numpy=True),
        "scipy least_squares(trf, bounds), analytic jac": lambda: scipy_solve(skel),
        "ikpy inverse_kinematics": lambda: ikpy_solve(skel),
        "roboticstoolbox ETS.ik_LM (position mask)": lambda: rtb_solve(skel),
    }
    rows, stats, notes = [], {}, []
    for name, make in methods.items():
        try:
            solve = make()
        except ImportError as exc:
            notes.append(f"{name}: not installed ({exc.name})")
            continue
        solve(X[0])  # untimed: the first call loads what each solver loads lazily (kinlab: its compiled kernel)
        ok, its, ts = [], [], []
        for x in X:
            t0 = now()
            a, it = solve(x)
            ts.append(now() - t0)
            ok.append(success(skel, a, x))
            its.append(it)
        ts = np.array(ts)
        med_it = "n/a" if its[0] is None else f"{np.median(its):.0f}"
        stats[name] = (np.mean(ok), np.median(ts), np.percentile(ts, 95))
        rows.append(
            [name, f"{100 * np.mean(ok):.0f}%", med_it, fmt_time(np.median(ts)), fmt_time(np.percentile(ts, 95))]
        )
    B = 200 if quick else 1000
    XB = targets(skel, B, seed=SEED + 1)
    kl.solve_ik_batch(skel, XB[:2, None], [N_BONES - 1])  # untimed, as above
    t0 = now()
    rb = kl.solve_ik_batch(skel, XB[:, None], [N_BONES - 1])
    tb = now() - t0
    okb = np.mean([success(skel, rb.angles[i], XB[i]) for i in range(B)])
    rows.append(
        [
            f"kinlab solve_ik_batch, {B} targets at once",
            f"{100 * okb:.0f}%",
            f"{np.median(rb.iterations):.0f}",
            f"{fmt_time(tb / B)} per target",
            "",
        ]
    )
    sec.body.append(
        f"Limits: twists ±{TWIST:g}°, bend ±{BEND:g}° on every bone; targets are tips of random poses inside the "
        f"limits (seed {SEED}); every solver starts from rest. Success = tip within {TOL:g} of the target (chain "
        "length 1) and the angles inside the limits, judged by kinlab's FK of the returned angles. Iterations: PGD "
        "steps, LM iterations (kinlab, restarts included), function evaluations (scipy), LM iterations over all "
        "searches (roboticstoolbox); ikpy does not report them. Each target is solved once, after one untimed "
        "solve per method (which loads what the method loads lazily: kinlab its compiled kernel); times are per "
        "target." + (" " + "; ".join(notes) + "." if notes else "")
    )
    sec.body.append(table(["method", "success", "median iterations", "median time", "p95 time"], rows))
    k = stats.get("kinlab solve_ik")
    if k:
        sec.targets.append(Target("solve_ik success rate (%)", 100 * k[0], "100", k[0] == 1.0))
        sec.targets.append(Target("solve_ik median (ms)", 1e3 * k[1], "≤ 1.0", k[1] <= 1e-3))
        for peer, goal in [("scipy least_squares(trf, bounds), analytic jac", 20), ("ikpy inverse_kinematics", 20)]:
            if peer in stats:
                r = stats[peer][1] / k[1]
                sec.targets.append(Target(f"{peer.split(' ')[0]} median / solve_ik median", r, f"≥ {goal}", r >= goal))
    fd = stats.get(f"textbook PGD, FD Jacobian ({pgd_iters} iterations max)")
    an = stats.get(f"textbook PGD, analytic Jacobian ({pgd_iters} iterations max)")
    if fd and an:
        sec.targets.append(Target("PGD FD median / PGD analytic median", fd[1] / an[1], "≥ 5", fd[1] / an[1] >= 5))
    sec.targets.append(Target("solve_ik_batch ms per target", 1e3 * tb / B, "≤ 0.1", tb / B <= 1e-4))
    sec.targets.append(Target("solve_ik_batch success rate (%)", 100 * okb, "100", okb == 1.0))
    return sec


# --- five effectors on limbed trees --------------------------------------------------------------


def tree_rigs(count: int) -> list[tuple[str, kl.Skeleton, np.ndarray]]:
    """``count`` random limbed trees of 15-25 bones (seeds 100, 101, ...), the demo character with
    its head, hands and feet, and the course rigs with their effector where ../shared has them."""
    rigs = []
    for seed in range(100, 100 + count):
        rng = np.random.default_rng(seed)
        skel, bones = limbed_tree(rng, int(rng.integers(15, 26)))
        rigs.append((f"tree {seed}", skel, bones))
    rigs.append(("demo character", kl.demo_rig("character").skeleton, np.array([2, 5, 8, 11, 14])))
    for path in sorted(COURSE_RIGS.glob("*.json")):
        rig = kl.read_rig(path)
        rigs.append((f"course rig {path.stem}", rig.skeleton, np.array(rig.ik_bones or [rig.skeleton.n_bones - 1])))
    return rigs


def rig_size(skel: kl.Skeleton) -> float:
    """The diagonal of the rest pose's bounding box (tails and tips)."""
    return float(np.linalg.norm(np.ptp(np.concatenate([kl.tails(skel), kl.tips(skel)]), axis=0)))


def feasible_poses(skel: kl.Skeleton, count: int, seed: int) -> np.ndarray:
    """Uniform inside the joint limits and within ±90°: (count, n, 3) degrees."""
    lo, hi = np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90)
    return np.random.default_rng(seed).uniform(lo, hi, (count, *lo.shape))


def drag(skel: kl.Skeleton, bones: np.ndarray, pose: np.ndarray, steps: int, seed: int) -> np.ndarray:
    """Targets along a feasible pose path whose tips move 1% of the rig's size per step: (steps, k, 3)."""
    lo, hi = np.maximum(skel.xzx_min, -90), np.minimum(skel.xzx_max, 90)
    step = np.random.default_rng(seed).normal(size=pose.shape) * (lo < hi)
    out = []
    for _ in range(steps):
        moved = kl.tips(skel.at(np.clip(pose + step, lo, hi)), bones) - kl.tips(skel.at(pose), bones)
        step *= 0.01 * rig_size(skel) / np.abs(moved).max()
        pose = np.clip(pose + step, lo, hi)
        out.append(kl.tips(skel.at(pose), bones))
    return np.array(out)


def scipy_tree_solver(skel: kl.Skeleton, bones: np.ndarray):
    """scipy's bounded least squares (trf) on the free angles, kinlab's analytic Jacobian."""
    from scipy.optimize import least_squares

    lo, hi = skel.xzx_min.ravel(), skel.xzx_max.ravel()
    free = lo < hi

    def solve(start: np.ndarray | None, x: np.ndarray) -> tuple[np.ndarray, None]:
        a = np.zeros(lo.size) if start is None else start.ravel().copy()

        def pose(z):
            a[free] = z
            return skel.at(a)

        fit = least_squares(
            lambda z: (kl.tips(pose(z), bones) - x).ravel(),
            a[free],
            jac=lambda z: kl.kinematics_jacobian(pose(z), bones)[:, free],
            bounds=(lo[free], hi[free]),
            method="trf",
            x_scale="jac",
        )
        a[free] = fit.x
        return a.reshape(-1, 3), None

    return solve


def kinlab_tree_solver(skel: kl.Skeleton, bones: np.ndarray):
    """Cold (``start`` None): from the skeleton's rest pose, with restarts; warm: from ``start``."""

    def solve(start: np.ndarray | None, x: np.ndarray) -> tuple[np.ndarray, int]:
        res = kl.solve_ik(skel, x, bones) if start is None else kl.solve_ik(skel, x, bones, a0=start)
        return res.angles, res.iterations

    return solve


def run_trees(quick: bool) -> Section:
    n_rigs, n_targets, n_drags, n_scipy = (3, 10, 2, 2) if quick else (10, 40, 5, 6)
    rigs = tree_rigs(n_rigs)
    sec = Section(
        f"Inverse kinematics: five effectors on {n_rigs} limbed trees of 15-25 bones and the demo character"
        + (" (quick)" if quick else "")
    )
    names = {"kinlab solve_ik (defaults)": kinlab_tree_solver, "scipy least_squares(trf, bounds)": scipy_tree_solver}
    stats = {name: {"ok": [], "cold": [], "warm": [], "warm_ok": []} for name in names}
    per_rig = []
    for rig_name, skel, bones in rigs:
        size = rig_size(skel)
        poses = feasible_poses(skel, n_targets, seed=SEED)
        goals = kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses))
        for name, make in names.items():
            solve, st = make(skel, bones), stats[name]
            kinlab = name.startswith("kinlab")
            solve(None, goals[0])  # untimed, as in the chain's table
            times, its, ok = [], [], []
            for x in goals[: n_targets if kinlab else n_scipy]:  # cold: from the rest pose (scipy is slow)
                t0 = now()
                a, it = solve(None, x)
                times.append(now() - t0)
                ok.append(_reached(skel, bones, a, x, size))
                its.append(it)
            if len(bones) == 5:  # the five-effector figures
                st["cold"] += times
                st["ok"] += ok
            if kinlab:
                per_rig.append((rig_name, len(bones), np.array(times), np.array(its), np.mean(ok)))
            for d in range(n_drags if kinlab else 1):  # warm: follow a drag from the previous answer
                a = poses[d]
                for x in drag(skel, bones, poses[d], 10, seed=d):
                    t0 = now()
                    a, _ = solve(a, x)
                    st["warm"].append(now() - t0)
                    st["warm_ok"].append(_reached(skel, bones, a, x, size))
    rows = []
    for name, st in stats.items():
        cold, warm = np.array(st["cold"]), np.array(st["warm"])
        rows.append(
            [
                name,
                f"{100 * np.mean(st['ok']):.1f}% of {len(cold)}",
                fmt_time(np.median(cold)),
                fmt_time(np.percentile(cold, 95)),
                f"{100 * np.mean(st['warm_ok']):.0f}% of {len(warm)}",
                fmt_time(np.median(warm)),
            ]
        )
    sec.body.append(
        "Rigs: `limbed_tree` of tests/strategies.py (seeds 100-"
        f"{99 + n_rigs}: a spine and four limbs, hinges, turntables, ball joints and pinned bones with limits "
        "like the course rigs', some free twists), the demo character (head, hands, feet) and the course rigs "
        "of ../shared/data/course-rigs with their one effector (per-rig table only). Targets: the effector tips "
        f"of random poses inside the limits and within ±90° (seed {SEED}). Success: every effector within 1e-6 of "
        "the rig's size (its rest bounding-box diagonal; of 1 unit, solve_ik's default tol, for the smaller course "
        "rigs) and the angles inside the limits, judged by kinlab's FK "
        "of the returned angles. Cold: from the rest pose. Warm: each solve starts from the previous answer "
        "(`a0`) while the targets follow a feasible pose path, their tips moving 1% of the rig's size per step "
        f"(10 steps, {n_drags} paths per rig for kinlab, 1 for scipy). scipy solves the first {n_scipy} targets "
        "of each rig only (it is slow); both in this one run."
    )
    sec.body.append(table(["method", "cold success", "cold median", "cold p95", "warm success", "warm median"], rows))
    per_rig_rows = [
        [
            name,
            str(k),
            f"{100 * ok:.0f}%",
            fmt_time(np.median(t)),
            fmt_time(np.percentile(t, 95)),
            f"{np.median(it):.0f} / {np.percentile(it, 95):.0f} / {it.max()}",
        ]
        for name, k, t, it, ok in per_rig
    ]
    sec.body.append("kinlab solve_ik per rig, cold (iterations: restarts included, a round of 8 counts once):")
    sec.body.append(
        table(["rig", "effectors", "success", "median", "p95", "iterations median / p95 / max"], per_rig_rows)
    )
    k, sp = stats["kinlab solve_ik (defaults)"], stats["scipy least_squares(trf, bounds)"]
    ok, med, p95, wmed = np.mean(k["ok"]), np.median(k["cold"]), np.percentile(k["cold"], 95), np.median(k["warm"])
    worst = max(np.median(t) for _, _, t, _, _ in per_rig)
    sec.targets.append(Target("five effectors: solve_ik success rate (%)", 100 * ok, "≥ 99", ok >= 0.99))
    sec.targets.append(Target("five effectors: solve_ik cold median (ms)", 1e3 * med, "≤ 3", med <= 3e-3))
    sec.targets.append(Target("solve_ik cold median of the slowest rig (ms)", 1e3 * worst, "≤ 3", worst <= 3e-3))
    sec.targets.append(Target("five effectors: solve_ik cold p95 (ms)", 1e3 * p95, "≤ 15", p95 <= 15e-3))
    sec.targets.append(Target("five effectors: solve_ik warm median (ms)", 1e3 * wmed, "≤ 1", wmed <= 1e-3))
    r = np.median(sp["cold"]) / med
    sec.targets.append(Target("five effectors: scipy cold median / solve_ik cold median", r, "> 1", r > 1))
    return sec


def _reached(skel: kl.Skeleton, bones: np.ndarray, a: np.ndarray, x: np.ndarray, size: float) -> bool:
    a = np.asarray(a, float).reshape(skel.n_bones, 3)
    inside = bool(np.all(a >= skel.xzx_min - 1e-9) and np.all(a <= skel.xzx_max + 1e-9))
    miss = float(np.linalg.norm(kl.tips(skel.at(a), bones) - x, axis=-1).max())
    return inside and miss <= 1e-6 * max(size, 1.0)  # solve_ik's default tol is 1e-6 units


# --- where the time goes, and how the searches run (python benchmarks/bench_ik.py) --------------


def profile(count: int = 100, top: int = 12) -> None:
    """cProfile of ``count`` cold chain solves: the functions that take the most time (with what they
    call), as shares of the whole; kinlab's compiled iteration unless ``KINLAB_NO_NUMBA=1``."""
    import cProfile
    import pstats

    skel = chain()
    X = targets(skel, count)
    kl.solve_ik(skel, X[0][None], [N_BONES - 1])  # warm the caches (the chain's prepared structure, the kernel)
    iterations = sum(kl.solve_ik(skel, x[None], [N_BONES - 1]).iterations for x in X)
    prof = cProfile.Profile()
    prof.enable()
    for x in X:
        kl.solve_ik(skel, x[None], [N_BONES - 1])
    prof.disable()
    stats = pstats.Stats(prof)
    print(f"{count} cold solves of the {N_BONES}-bone chain, {iterations} LM iterations in all; by cumulative time:")
    rows = sorted(stats.stats.items(), key=lambda item: -item[1][3])
    for (path, line, name), (_, calls, tottime, cumulative, _) in rows[1 : top + 1]:
        where = f"{path.rsplit('/', 1)[-1]}:{line} {name}" if line else name
        share, own = 100 * cumulative / stats.total_tt, 100 * tottime / stats.total_tt
        print(f"  {share:5.1f}%  (own {own:4.1f}%)  {calls:6d} calls  {where}")


def searches(count: int = 40) -> None:
    """How the cold five-effector solves run (trees and demo character, seed ``SEED``): per solve, the
    LM runs (the first attempt, then rounds of restarts and a polish) and the iterations of each."""
    from kinlab.ik import solver

    runs: list[int] = []
    plain = solver._levenberg_marquardt

    def counted(prob, run, rows, best, report):  # the iterations of each run, from the problem's count
        before = best.its.copy()
        plain(prob, run, rows, best, report)
        runs.append(int((best.its - before).max()))

    per_solve = []
    solver._levenberg_marquardt = counted
    try:
        for _, skel, bones in tree_rigs(10):
            if len(bones) != 5:
                continue
            poses = feasible_poses(skel, count, seed=SEED)
            for x in kl.tips(skel, bones, T=kl.forward_kinematics(skel, poses)):
                runs.clear()
                kl.solve_ik(skel, x, bones)
                per_solve.append(list(runs))
    finally:
        solver._levenberg_marquardt = plain
    n_runs = np.array([len(r) for r in per_solve])
    first = np.array([r[0] for r in per_solve])
    later = np.array([i for r in per_solve for i in r[1:]])
    print(f"{len(per_solve)} cold five-effector solves: LM runs per solve (1 = the first attempt alone):")
    for k in range(1, n_runs.max() + 1):
        if (n_runs == k).any():
            print(f"  {k} run(s): {100 * np.mean(n_runs == k):5.1f}% of the solves")
    print(f"  iterations of the first attempt: median {np.median(first):.0f}, p95 {np.percentile(first, 95):.0f}")
    if later.size:
        print(f"  iterations of each later run: median {np.median(later):.0f}, p95 {np.percentile(later, 95):.0f}")


if __name__ == "__main__":
    profile()
    searches()
