"""FK: a 100-bone chain and a 1,000-bone random tree, one pose and a batch of 1,000 poses."""

from __future__ import annotations

import math

import numpy as np
from _common import Section, Target, compare, fmt_time, table

import kinlab as kl
from kinlab._frames import engine


def chain(n: int, rng: np.random.Generator) -> kl.Skeleton:
    return kl.Skeleton.from_joints(np.cumsum(rng.normal(size=(n + 1, 3)), axis=0))


def random_tree(n: int, rng: np.random.Generator) -> kl.Skeleton:
    """Parent of bone i uniform among bones 0..i-1; child tails on parent tips; random rest rotations."""
    parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n)])
    length = rng.uniform(0.1, 1.0, n)
    rest = np.tile(np.eye(4), (n, 1, 1))
    q = rng.normal(size=(n, 4))
    rest[:, :3, :3] = kl.rotations.quaternion_to_rotation(q / np.linalg.norm(q, axis=1, keepdims=True))
    for i in range(1, n):
        p = parent[i]
        rest[i, :3, 3] = rest[p, :3, 0] * length[p] + rest[p, :3, 3]
    return kl.Skeleton(parent, rest, length)


# --- plain recursive numpy: what one writes from the FK formula (README, Conventions) --------------


def _euler4(t1: float, t2: float, t3: float) -> np.ndarray:
    """Rx(t3) Rz(t2) Rx(t1) as a 4x4, from its closed form (degrees)."""
    r1, r2, r3 = math.radians(t1), math.radians(t2), math.radians(t3)
    c1, c2, c3, s1, s2, s3 = math.cos(r1), math.cos(r2), math.cos(r3), math.sin(r1), math.sin(r2), math.sin(r3)
    return np.array(
        [
            [c2, -s2 * c1, s2 * s1, 0.0],
            [c3 * s2, c3 * c2 * c1 - s3 * s1, -c3 * c2 * s1 - s3 * c1, 0.0],
            [s3 * s2, s3 * c2 * c1 + c3 * s1, -s3 * c2 * s1 + c3 * c1, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def recursive_fk(parent, rest, rest_inv, xzx) -> np.ndarray:
    """T[i] = T[parent] · rest · R · rest⁻¹ by memoised recursion (rest⁻¹ precomputed)."""
    n = len(parent)
    T: list = [None] * n

    def get(i):
        if T[i] is None:
            up = get(parent[i]) if parent[i] >= 0 else np.eye(4)
            T[i] = up @ rest[i] @ _euler4(*xzx[i]) @ rest_inv[i]
        return T[i]

    for i in range(n):
        get(i)
    return np.array(T)


def recursive_fk_batch(parent, order, rest, rest_inv, xzx) -> np.ndarray:
    """The same recursion, bone by bone in topological order, vectorised over the P poses."""
    a = np.radians(xzx)
    c, s = np.cos(a), np.sin(a)
    P, n = xzx.shape[:2]
    T = np.empty((P, n, 4, 4))
    for i in order:
        R = np.zeros((P, 4, 4))
        c1, c2, c3, s1, s2, s3 = c[:, i, 0], c[:, i, 1], c[:, i, 2], s[:, i, 0], s[:, i, 1], s[:, i, 2]
        R[:, 0] = np.stack([c2, -s2 * c1, s2 * s1, 0 * c1], axis=-1)
        R[:, 1] = np.stack([c3 * s2, c3 * c2 * c1 - s3 * s1, -c3 * c2 * s1 - s3 * c1, 0 * c1], axis=-1)
        R[:, 2] = np.stack([s3 * s2, s3 * c2 * c1 + c3 * s1, -s3 * c2 * s1 + c3 * c1, 0 * c1], axis=-1)
        R[:, 3, 3] = 1.0
        L = rest[i] @ R @ rest_inv[i]
        T[:, i] = L if parent[i] < 0 else T[:, parent[i]] @ L
    return T


# --- peers ------------------------------------------------------------------------------------------


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw with R = Rz(y) Ry(p) Rx(r)."""
    p = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    return math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0])


def joint_offsets(skel: kl.Skeleton) -> np.ndarray:
    """off[i] = rest[parent]⁻¹ · rest[i]: bone i's canonical frame is F_i = F_parent · off[i] · Rx(θ3) Rz(θ2) Rx(θ1)."""
    rest = skel.rest_T
    off = rest.copy()
    has = skel.parent >= 0
    off[has] = kl.rotations.rigid_inverse(rest[skel.parent[has]]) @ rest[has]
    return off


def urdf(skel: kl.Skeleton) -> str:
    """The skeleton as URDF: 3 revolute joints per bone (x: θ3, z: θ2, x: θ1); link b{i} = bone i's canonical frame."""
    off = joint_offsets(skel)
    parts = ['<robot name="kinlab">', '<link name="base"/>']
    for i in skel.order.tolist():
        up = "base" if skel.parent[i] < 0 else f"b{i}"
        up = "base" if skel.parent[i] < 0 else f"b{skel.parent[i]}"
        xyz = " ".join(repr(float(v)) for v in off[i, :3, 3])
        rpy = " ".join(repr(v) for v in _rpy(off[i, :3, :3]))
        links = [f"b{i}a", f"b{i}b", f"b{i}"]
        for k, (axis, child) in enumerate(zip(["1 0 0", "0 0 1", "1 0 0"], links, strict=True)):
            origin = f'<origin xyz="{xyz}" rpy="{rpy}"/>' if k == 0 else '<origin xyz="0 0 0" rpy="0 0 0"/>'
            parts += [
                f'<link name="{child}"/>',
                f'<joint name="j{i}{"abc"[k]}" type="continuous"><parent link="{up}"/><child link="{child}"/>'
                f'{origin}<axis xyz="{axis}"/></joint>',
            ]
            up = child
    parts.append("</robot>")
    return "\n".join(parts)


def ikpy_chain(skel: kl.Skeleton):
    """An ikpy Chain for a kinlab chain (ikpy handles chains only), with its joint vector builder."""
    from ikpy.chain import Chain
    from ikpy.link import OriginLink, URDFLink

    off = joint_offsets(skel)
    links = [OriginLink()]
    for i in skel.order.tolist():
        for k, axis in enumerate([(1, 0, 0), (0, 0, 1), (1, 0, 0)]):
            t = off[i, :3, 3] if k == 0 else np.zeros(3)
            rpy = _rpy(off[i, :3, :3]) if k == 0 else (0.0, 0.0, 0.0)
            links.append(URDFLink(f"j{i}{'abc'[k]}", np.array(t), np.array(rpy), rotation=np.array(axis, float)))
    return Chain(links, active_links_mask=[False] + [True] * (len(links) - 1))


def ikpy_angles(skel: kl.Skeleton, xzx: np.ndarray) -> np.ndarray:
    """Joint vector for ikpy_chain: origin link, then (θ3, θ2, θ1) per bone in radians."""
    return np.concatenate([[0.0], np.radians(xzx[skel.order][:, ::-1]).ravel()])


def kinpy_angles(skel: kl.Skeleton, xzx: np.ndarray) -> dict[str, float]:
    r = np.radians(xzx)
    return {f"j{i}{'abc'[k]}": float(r[i, 2 - k]) for i in range(skel.n_bones) for k in range(3)}


def run(quick: bool = False) -> Section:
    rng = np.random.default_rng(0)
    sec = Section("Forward kinematics")
    rows = []
    notes = []
    for label, skel in [("100-bone chain", chain(100, rng)), ("1,000-bone random tree", random_tree(1000, rng))]:
        n = skel.n_bones
        depth = int(engine(skel).depth.max()) + 1
        a = rng.uniform(-90, 90, (n, 3))
        batch = rng.uniform(-90, 90, (100 if quick else 1000, n, 3))
        rest, rest_inv = skel.rest_T, kl.rotations.rigid_inverse(skel.rest_T)
        posed = skel.at(a)
        T = kl.forward_kinematics(posed)
        np.testing.assert_allclose(recursive_fk(skel.parent, rest, rest_inv, a), T, atol=1e-9)
        Tb = kl.forward_kinematics(skel, batch)
        np.testing.assert_allclose(recursive_fk_batch(skel.parent, skel.order, rest, rest_inv, batch), Tb, atol=1e-9)
        frames = T @ rest  # bone canonical frames, what the peers report per link
        single = {
            "kinlab forward_kinematics": lambda posed=posed: kl.forward_kinematics(posed),
            "plain recursive numpy": lambda s=skel, r=rest, ri=rest_inv, a=a: recursive_fk(s.parent, r, ri, a),
        }
        try:
            import kinpy

            kchain = kinpy.build_chain_from_urdf(urdf(skel))
            th = kinpy_angles(skel, a)
            got = kchain.forward_kinematics(th)
            err = max(np.abs(got[f"b{i}"].matrix() - frames[i]).max() for i in range(n))
            assert err < 1e-8, f"kinpy frames differ from kinlab by {err}"
            single["kinpy forward_kinematics"] = lambda kc=kchain, th=th: kc.forward_kinematics(th)
        except ImportError:
            notes.append("kinpy is not installed: not measured")
        if skel.parent[1:].tolist() == list(range(n - 1)):
            try:
                ichain = ikpy_chain(skel)
                q = ikpy_angles(skel, a)
                got = ichain.forward_kinematics(q, full_kinematics=True)
                err = max(np.abs(got[3 * (i + 1)] - frames[i]).max() for i in range(n))
                assert err < 1e-8, f"ikpy frames differ from kinlab by {err}"
                single["ikpy forward_kinematics (all frames)"] = lambda c=ichain, q=q: c.forward_kinematics(
                    q, full_kinematics=True
                )
            except ImportError:
                notes.append("ikpy is not installed: not measured")
        res = compare(single, repeats=7 if quick else 15)
        kl_t = res["kinlab forward_kinematics"].median
        for name, t in res.items():
            rows.append([label, "1 pose", name, fmt_time(t.median), f"{t.median / kl_t:.1f}×"])
        bres = compare(
            {
                "kinlab forward_kinematics (batched)": lambda s=skel, b=batch: kl.forward_kinematics(s, b),
                "recursive numpy, vectorised over poses": lambda s=skel, r=rest, ri=rest_inv, b=batch: (
                    recursive_fk_batch(s.parent, s.order, r, ri, b)
                ),
            },
            repeats=5 if quick else 9,
        )
        P = len(batch)
        kb = bres["kinlab forward_kinematics (batched)"].median
        for name, t in bres.items():
            rows.append(
                [
                    label,
                    f"{P} poses",
                    name,
                    f"{fmt_time(t.median)} ({fmt_time(t.median / P)}/pose)",
                    f"{t.median / kb:.1f}×",
                ]
            )
        for name in ("kinpy forward_kinematics", "ikpy forward_kinematics (all frames)"):
            if name in res:  # no batch API: one call per pose
                rows.append(
                    [
                        label,
                        f"{P} poses",
                        name + ", one call per pose",
                        f"{fmt_time(res[name].median)}/pose",
                        f"{res[name].median * P / kb:.0f}×",
                    ]
                )
        rec = res["plain recursive numpy"].median / kl_t
        if label.startswith("100"):
            sec.targets.append(Target(f"{label}: recursive numpy / kinlab", rec, "≥ 8", rec >= 8))
            if "ikpy forward_kinematics (all frames)" in res:
                r = res["ikpy forward_kinematics (all frames)"].median / kl_t
                sec.targets.append(Target(f"{label}: ikpy / kinlab", r, "≥ 8", r >= 8))
        else:
            sec.targets.append(Target(f"{label}: recursive numpy / kinlab", rec, "≥ 30", rec >= 30))
        sec.targets.append(Target(f"{label}: kinlab batched, µs per pose", kb / P * 1e6, "≤ 20", kb / P <= 20e-6))
        notes.append(f"{label}: depth {depth}")
    sec.body.append(
        "Peers are built as equivalent chains (3 revolute joints per bone: x, z, x) from a generated URDF "
        "(kinpy) or ikpy links, and their frames are checked against kinlab's before timing. "
        "ikpy handles serial chains only. pytorch-kinematics was not installed (it needs torch). "
        + "; ".join(notes)
        + "."
    )
    sec.body.append(table(["skeleton", "poses", "method", "median", "time / kinlab"], rows))
    return sec
