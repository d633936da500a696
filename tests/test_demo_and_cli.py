import subprocess
import sys

import numpy as np
import pytest

import kinlab as kl
from kinlab.cli import main


@pytest.mark.parametrize("name", sorted(kl.demo_rigs()))
def test_demo_rigs_are_complete_and_consistent(name):
    rig = kl.demo_rig(name)
    skel = rig.skeleton
    assert rig.vertices is not None and rig.faces is not None and rig.weights is not None
    np.testing.assert_allclose(rig.weights.sum(axis=1), 1.0, atol=1e-12)
    assert (rig.weights >= 0).all()
    assert rig.animation.n_keys > 0 and rig.ik_bones
    assert np.isfinite(skel.xzx_min).any()  # has real joint limits
    # The animation stays inside the joint limits.
    poses = rig.animation.sample(np.linspace(rig.animation.start, rig.animation.end, 200))
    assert (poses >= skel.xzx_min - 1e-9).all() and (poses <= skel.xzx_max + 1e-9).all()
    # Closed meshes: every edge is shared by exactly two faces.
    edges = np.sort(rig.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert (counts == 2).all()


def test_demo_rigs_are_fresh_objects():
    a, b = kl.demo_rig("finger"), kl.demo_rig("finger")
    a.skeleton.xzx = np.ones((4, 3))
    np.testing.assert_array_equal(b.skeleton.xzx, 0)


def test_unknown_demo_rig():
    with pytest.raises(kl.KinlabError, match="demo rig 'dragon' does not exist; expected one of"):
        kl.demo_rig("dragon")


def test_smooth_finger_weights_blend_at_joints():
    rig = kl.demo_rig("finger")
    x = rig.vertices[:, 0]
    mid_bone = np.abs(x - 0.2) < 0.02
    at_joint = np.abs(x - 0.4) < 0.005
    assert rig.weights[mid_bone, 0].min() > 0.95
    assert 0.3 < rig.weights[at_joint, 0].mean() < 0.7


def test_cli_demo_report(capsys):
    assert main(["demo", "--no-render"]) == 0
    out = capsys.readouterr().out
    assert "robot-arm" in out and "bones        6" in out and "tip path     hand:" in out


def test_cli_info_and_errors(tmp_path, capsys):
    kl.write_rig(kl.demo_rig("finger"), tmp_path / "f.json")
    assert main(["info", str(tmp_path / "f.json")]) == 0
    assert "finger" not in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{")
    assert main(["info", str(tmp_path / "bad.json")]) == 1
    assert "bad.json: line 1" in capsys.readouterr().err


def test_console_script_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "kinlab", "--help"], capture_output=True, text=True, check=True).stdout
    for command in ("demo", "info", "render", "rigs"):
        assert command in out
