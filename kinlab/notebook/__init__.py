"""Notebook layer: live 3D views drawn in the browser (``live``), offscreen pictures (``viz``) and
the interactive widgets built on them (``widgets``).

Needs the ``jupyter`` extra (anywidget and ipywidgets; pyvista for pictures).  Nothing here is
imported by ``import kinlab``; the names load on first use (``kl.Scene``, ``kl.PoseWidget``,
``kl.viz``, ``kl.widgets``).
"""
