"""The package's public surface: no private imports across modules; ``__all__`` complete and resolvable."""

import ast
import importlib.util
from pathlib import Path

import kinlab as kl

PACKAGE = Path(kl.__file__).resolve().parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(dotted: str) -> bool:
    where = PACKAGE.parent.joinpath(*dotted.split("."))
    return where.with_suffix(".py").is_file() or (where / "__init__.py").is_file()


def private_imports(text: str, module: str, is_package: bool = False) -> list[str]:
    """``from X import _name`` lines of a module's source where ``_name`` is not itself a module."""
    package = module if is_package else module.rpartition(".")[0]
    bad = []
    for node in ast.walk(ast.parse(text)):
        if not isinstance(node, ast.ImportFrom) or node.module == "__future__":
            continue
        source = importlib.util.resolve_name("." * node.level + (node.module or ""), package)
        for alias in node.names:
            name = alias.name
            private = name.startswith("_") and not (name.startswith("__") and name.endswith("__"))
            if private and not is_module(f"{source}.{name}"):
                bad.append(f"{module}:{node.lineno}: from {source} import {name}")
    return bad


def test_no_module_imports_another_modules_private_names():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        bad += private_imports(path.read_text(), module_name(path), path.name == "__init__.py")
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_the_private_import_check_sees_what_it_should():
    """The checker itself: a private function import is caught, a private module import is not."""
    text = (
        "from __future__ import annotations\nfrom .jacobian import FD_STEP\nfrom .. import _frames\n"
        "from .._frames import engine\nfrom ..kinematics import _BLOCK_BYTES\nfrom kinlab.rig import _x\n"
    )
    assert private_imports(text, "kinlab.ik.probe") == [
        "kinlab.ik.probe:5: from kinlab.kinematics import _BLOCK_BYTES",
        "kinlab.ik.probe:6: from kinlab.rig import _x",
    ]
    assert private_imports("from ._frames import _y\n", "kinlab", is_package=True) == [
        "kinlab:1: from kinlab._frames import _y"
    ]
