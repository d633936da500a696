"""Notebook layer: offscreen pictures (``viz``) and interactive widgets (``widgets``).

Needs the ``jupyter`` extra (pyvista, ipywidgets).  Nothing here is imported by ``import kinlab``;
the names load on first use (``kl.Scene``, ``kl.PoseWidget``, ``kl.viz``, ``kl.widgets``).
"""
