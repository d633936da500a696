"""Notebook layer: offscreen pictures (``viz``) and interactive widgets (``widgets``).

Needs the ``jupyter`` extra (pyvista, ipywidgets).  Nothing here is imported by ``import kinlab``;
the names load on first use (``kl.Scene``, ``kl.PoseWidget``, ``kl.viz``, ``kl.widgets``).
"""

import importlib.util

# What the notebook layer imports; `kinlab.__all__` lists the notebook names only where they load.
REQUIRES = ("pyvista", "ipywidgets")


def available() -> bool:
    """Whether the notebook layer's requirements (the ``jupyter`` extra) are installed."""
    return all(importlib.util.find_spec(name) is not None for name in REQUIRES)
