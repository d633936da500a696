"""Reading a submission: a ``.py`` file, a ``.ipynb`` notebook, or a folder holding one of them.

The code becomes *chunks* run one after another in the student process: the top-level
statements of a ``.py`` file, or of each notebook code cell in order.  A chunk that fails costs
only what it would have defined.  In notebooks, IPython's own syntax is not Python: line magics
(``%matplotlib inline``), shell escapes (``!pip install``, ``x = !ls``) and help (``np.dot?``) are
skipped, and so are cells of a non-Python cell magic (``%%bash``); ``%%time`` and the like run
their body.
"""

from __future__ import annotations

import ast
import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import KinlabValueError

__all__ = ["Submission", "SubmissionError", "read_submission"]

_MAGIC = re.compile(r"^(\s*)([%!].*|\w+\s*=\s*[%!].*|[\w.]+\?\??)\s*$")
_PYTHON_CELL_MAGICS = {"time", "timeit", "capture", "prun", "python", "python3", "debug"}


class SubmissionError(KinlabValueError):
    """The submission could not be read at all (no file, several candidates, not a notebook)."""


@dataclass(frozen=True)
class Submission:
    path: Path
    chunks: list[dict]
    sha256: str

    @property
    def label(self) -> str:
        return self.path.name


def _find(path: Path, names: tuple[str, ...]) -> Path:
    if path.is_file():
        return path
    if not path.is_dir():
        raise SubmissionError(f"{path}: no such file or folder")
    for name in names:  # the expected file name first (kinematics.py / kinematics.ipynb)
        if (path / name).is_file():
            return path / name
    found = sorted(p for p in path.rglob("*") if p.suffix in (".py", ".ipynb") and ".ipynb_checkpoints" not in p.parts)
    if len(found) == 1:
        return found[0]
    if not found:
        raise SubmissionError(f"{path}: the folder holds no .py or .ipynb file to grade")
    raise SubmissionError(
        f"{path}: found {len(found)} candidate files ({', '.join(p.name for p in found[:5])}); "
        f"name the one to grade {' or '.join(names)}"
    )


def read_submission(path: str | Path, expected: tuple[str, ...] = ()) -> Submission:
    """Read a submission into chunks of code; ``expected`` names the file to look for in a folder."""
    path = _find(Path(path), expected)
    raw = path.read_bytes()
    text = raw.decode("utf-8", errors="replace")
    if path.suffix == ".ipynb":
        chunks = _notebook_chunks(path, text)
    elif path.suffix == ".py":
        chunks = _python_chunks(path.name, text)
    else:
        raise SubmissionError(f"{path}: expected a .py file or a .ipynb notebook")
    return Submission(path, chunks, hashlib.sha256(raw).hexdigest())


def _python_chunks(name: str, text: str, label: str | None = None) -> list[dict]:
    """One chunk per top-level statement (padded so tracebacks show the file's line numbers)."""
    label = label or name
    try:
        tree = ast.parse(text)
    except SyntaxError as exc:
        # Run it whole: compiling in the child reports the syntax error, costing what it defines.
        return [{"label": label, "filename": name, "source": text, "error": str(exc)}]
    lines = text.splitlines(keepends=True)
    chunks = []
    for node in tree.body:
        start = node.lineno - 1 if not getattr(node, "decorator_list", None) else node.decorator_list[0].lineno - 1
        source = "\n" * start + "".join(lines[start : node.end_lineno])
        chunks.append({"label": f"{label}, line {start + 1}", "filename": name, "source": source})
    return chunks


def _notebook_chunks(path: Path, text: str) -> list[dict]:
    try:
        nb = json.loads(text)
        cells = nb["cells"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise SubmissionError(f"{path}: not a Jupyter notebook (expected JSON with a 'cells' list)") from None
    chunks = []
    for i, cell in enumerate(cells):
        if not isinstance(cell, dict) or cell.get("cell_type") != "code":
            continue
        src = cell.get("source", "")
        lines = ("".join(src) if isinstance(src, list) else str(src)).splitlines()
        if lines and lines[0].lstrip().startswith("%%"):
            if lines[0].lstrip()[2:].split(" ")[0] not in _PYTHON_CELL_MAGICS:
                continue  # %%bash, %%html, %%writefile ...: not Python
            lines[0] = "# " + lines[0]
        src = "\n".join(_MAGIC.sub(r"\1# \2", line) for line in lines)
        chunks += _python_chunks(f"{path.name} cell {i + 1}", src, f"{path.name}, cell {i + 1}")
    return chunks
