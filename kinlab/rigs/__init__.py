"""Rig files (the course's JSON skeletons and animations, ``.dmat`` weights, meshes) and the
built-in procedural demo rigs."""

from .demo import demo_rig, demo_rigs, tube_mesh
from .files import read_dmat, read_mesh, read_rig, write_dmat, write_mesh, write_rig

__all__ = [
    "read_rig",
    "write_rig",
    "read_dmat",
    "write_dmat",
    "read_mesh",
    "write_mesh",
    "demo_rig",
    "demo_rigs",
    "tube_mesh",
]
