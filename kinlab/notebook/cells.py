"""The notebook-cell lifecycle of views and widgets: what a cell made on its latest run is closed
when that cell runs again, so re-running cells does not pile up views, threads or GL contexts."""

from __future__ import annotations

import sys
import weakref
from typing import Any

__all__ = ["own_by_cell"]

# What each notebook cell made on its latest run, so re-running a cell closes the old objects.
_CELL_OWNED: dict[str, tuple[int, list[weakref.ref]]] = {}
_current_cell: list[Any] = [None, 0]  # [cell id or None, run number]


def _cell_hook(info: Any) -> None:
    _current_cell[0] = getattr(info, "cell_id", None)
    _current_cell[1] += 1


def _install_cell_hook() -> None:
    shell = sys.modules.get("IPython") and sys.modules["IPython"].get_ipython()
    if shell is None or _cell_hook in shell.events.callbacks["pre_run_cell"]:
        return
    shell.events.register("pre_run_cell", _cell_hook)
    if _current_cell[0] is None:  # the running cell started before the hook existed
        _current_cell[0] = (getattr(shell, "parent_header", None) or {}).get("metadata", {}).get("cellId")


def own_by_cell(obj: Any) -> None:
    """Register ``obj`` (which has ``close()``) with the running notebook cell; on the cell's next
    run, the first object it makes closes everything the previous run made.

    Outside IPython (scripts, tests) nothing is registered or closed.
    """
    _install_cell_hook()
    cell, run = _current_cell
    if cell is None:
        return
    last_run, owned = _CELL_OWNED.get(cell, (run, []))
    if last_run != run:
        for ref in owned:
            old = ref()
            if old is not None:
                old.close()
        owned = []
    owned.append(weakref.ref(obj))
    _CELL_OWNED[cell] = (run, owned)
