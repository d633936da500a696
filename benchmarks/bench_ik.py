"""IK: a 10-bone chain of total length 1 with bend limits, 100 reachable targets, from rest."""

from __future__ import annotations

import time

import numpy as np
from _common import Section, Target, fmt_time, table

import kinlab as kl

N_BONES = 10
TWIST, BEND = 180.0, 60.0  # limits in degrees: twists θ1, θ3 in ±180, bend θ2 in ±60
TOL = 1e-4  # success: tip within this of its target (chain length 1) and inside the limits


def chain() -> kl.Skeleton:
    joints = np.column_stack([np.linspace(0, 1, N_BONES + 1), np.zeros((N_BONES + 1, 2))])
    hi = np.tile([TWIST, BEND, TWIST], (N_BONES, 1))
    return kl.Skeleton.from_joints(joints, xzx_min=-hi, xzx_max=hi)


def targets(skel: kl.Skeleton, count: int, seed: int = 0) -> np.ndarray:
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


def kinlab_solve(skel: kl.Skeleton):
    def solve(x):
        r = kl.solve_ik(skel, x[None], [N_BONES - 1], a0=np.zeros((N_BONES, 3)))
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
    skel = chain()
    count = 20 if quick else 100
    X = targets(skel, count)
    sec = Section(f"Inverse kinematics: {N_BONES}-bone chain, {count} targets" + (" (quick)" if quick else ""))
    pgd_iters = 200
    methods = {
        f"textbook PGD, FD Jacobian ({pgd_iters} iterations max)": lambda: pgd(skel, "fd", pgd_iters),
        f"textbook PGD, analytic Jacobian ({pgd_iters} iterations max)": lambda: pgd(skel, "analytic", pgd_iters),
        "kinlab solve_ik": lambda: kinlab_solve(skel),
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
        ok, its, ts = [], [], []
        for x in X:
            t0 = time.perf_counter()
            a, it = solve(x)
            ts.append(time.perf_counter() - t0)
            ok.append(success(skel, a, x))
            its.append(it)
        ts = np.array(ts)
        med_it = "n/a" if its[0] is None else f"{np.median(its):.0f}"
        stats[name] = (np.mean(ok), np.median(ts), np.percentile(ts, 90))
        rows.append(
            [name, f"{100 * np.mean(ok):.0f}%", med_it, fmt_time(np.median(ts)), fmt_time(np.percentile(ts, 90))]
        )
    B = 200 if quick else 1000
    XB = targets(skel, B, seed=1)
    t0 = time.perf_counter()
    rb = kl.solve_ik_batch(skel, XB[:, None], [N_BONES - 1], a0=np.zeros((N_BONES, 3)))
    tb = time.perf_counter() - t0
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
        f"limits (seed 0); every solver starts from rest. Success = tip within {TOL:g} of the target (chain length 1) "
        "and the angles inside the limits, judged by kinlab's FK of the returned angles. Iterations: PGD steps, LM "
        "iterations (kinlab, restarts included), function evaluations (scipy), LM iterations over all searches "
        "(roboticstoolbox); ikpy does not report them. Each target is solved once; times are per target."
        + (" " + "; ".join(notes) + "." if notes else "")
    )
    sec.body.append(table(["method", "success", "median iterations", "median time", "p90 time"], rows))
    k = stats.get("kinlab solve_ik")
    if k:
        sec.targets.append(Target("solve_ik success rate (%)", 100 * k[0], "100", k[0] == 1.0))
        sec.targets.append(Target("solve_ik median (ms)", 1e3 * k[1], "≤ 1.0", k[1] <= 1e-3))
        sec.targets.append(Target("solve_ik p90 (ms)", 1e3 * k[2], "≤ 2", k[2] <= 2e-3))
        for peer, goal in [("scipy least_squares(trf, bounds), analytic jac", 5), ("ikpy inverse_kinematics", 20)]:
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
