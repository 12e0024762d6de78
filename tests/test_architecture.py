"""The folder layout is the architecture: check the dependency rules and the style rules in code.

- protocol/ imports neither sitl_plant nor ilc_gcs (it is the contract both sides import);
- sitl_plant/ imports from ilc_gcs only the plain library ilc_gcs.learning (never link/process code);
- ilc_gcs.learning imports no link, process or transport code (no pymavlink, no zenoh);
- every public module-level function and class has a docstring (as python-control checks);
- no module is far over the 400-line guideline.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "sitl_plant", "ilc_gcs")


def _modules(package: str) -> list[Path]:
    return sorted(p for p in (ROOT / package).rglob("*.py") if "__pycache__" not in p.parts)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names.add(mod)
    return names


@pytest.mark.parametrize("path", _modules("protocol"), ids=lambda p: p.name)
def test_protocol_depends_on_neither_side(path):
    bad = {m for m in _imports(path) if m.split(".")[0] in ("sitl_plant", "ilc_gcs")}
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", _modules("sitl_plant"), ids=lambda p: p.name)
def test_plant_uses_only_the_plain_learning_library(path):
    bad = {m for m in _imports(path) if m.startswith("ilc_gcs") and not m.startswith("ilc_gcs.learning")}
    assert not bad, f"{path.name} imports ground-station code {bad}"


@pytest.mark.parametrize("path", _modules("ilc_gcs/learning"), ids=lambda p: p.name)
def test_learning_library_is_plain(path):
    bad = {m for m in _imports(path)
           if m.split(".")[0] in ("pymavlink", "zenoh", "sitl_plant") or m.startswith(("ilc_gcs.link", "ilc_gcs.fly"))}
    assert not bad, f"{path.name} imports {bad}"


def _public_undocumented(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    missing = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            if not ast.get_docstring(node):
                missing.append(node.name)
    return missing


@pytest.mark.parametrize("path", [p for pkg in PACKAGES for p in _modules(pkg)], ids=lambda p: str(p.relative_to(ROOT)))
def test_public_functions_and_classes_have_docstrings(path):
    assert not _public_undocumented(path), f"undocumented: {_public_undocumented(path)}"


@pytest.mark.parametrize("path", [p for pkg in PACKAGES for p in _modules(pkg)], ids=lambda p: str(p.relative_to(ROOT)))
def test_modules_stay_small(path):
    n = len(path.read_text().splitlines())
    assert n <= 450, f"{path.relative_to(ROOT)} has {n} lines; split it by responsibility"
