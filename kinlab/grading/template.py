"""The student template, generated from the instructor's solution.

Solution regions are marked in the solution file::

    def forward_kinematics(skeleton):
        \"\"\"docstring (kept)\"\"\"
        # HINT: comments outside the region are kept
        # BEGIN SOLUTION
        ...
        # END SOLUTION

and become ``raise NotImplementedError("forward_kinematics: ...")``.  Cells are marked with
``# %%`` (code) and ``# %% [markdown]`` (text, written as ``# `` comments), so the same source
also gives the notebook.
"""

from __future__ import annotations

import json
import re

__all__ = ["BEGIN", "END", "make_notebook", "make_template"]

BEGIN, END = "# BEGIN SOLUTION", "# END SOLUTION"
_DEF = re.compile(r"^(\s*)def\s+(\w+)\s*\(")


def make_template(solution: str, where: str = "solution") -> str:
    """The solution with each solution region replaced by ``raise NotImplementedError(...)``."""
    out: list[str] = []
    inside = False
    func = None
    for n, line in enumerate(solution.splitlines(), start=1):
        m = _DEF.match(line)
        if m and not inside:
            func = m.group(2)
        stripped = line.strip()
        if stripped == BEGIN:
            if inside:
                raise ValueError(f"{where}: line {n}: {BEGIN} inside another solution region")
            inside = True
            indent = line[: len(line) - len(line.lstrip())]
            name = func or "this part"
            out.append(f'{indent}raise NotImplementedError("{name}: write your solution here")')
        elif stripped == END:
            if not inside:
                raise ValueError(f"{where}: line {n}: {END} without {BEGIN}")
            inside = False
        elif not inside:
            out.append(line)
    if inside:
        raise ValueError(f"{where}: a {BEGIN} region is never closed with {END}")
    return "\n".join(out).rstrip() + "\n"


def make_notebook(source: str) -> str:
    """A Jupyter notebook (nbformat 4 JSON) from ``# %%``-marked Python source."""
    cells = []
    kind, buf = None, []

    def flush() -> None:
        text = "\n".join(buf).strip("\n")
        if kind is None and not text:
            return
        if kind == "markdown":
            text = "\n".join(re.sub(r"^# ?", "", line) for line in text.splitlines())
        lines = [line + "\n" for line in text.splitlines()]
        if lines:
            lines[-1] = lines[-1].rstrip("\n")
        cell = {"cell_type": kind or "code", "metadata": {}, "source": lines}
        if cell["cell_type"] == "code":
            cell.update(execution_count=None, outputs=[])
        cells.append(cell)

    for line in source.splitlines():
        if line.startswith("# %%"):
            flush()
            kind, buf = ("markdown" if "[markdown]" in line else "code"), []
        else:
            buf.append(line)
    flush()
    nb = {
        "cells": cells,
        "metadata": {
            "kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
            "language_info": {"name": "python"},
        },
        "nbformat": 4,
        "nbformat_minor": 5,
    }
    return json.dumps(nb, indent=1, ensure_ascii=False) + "\n"
