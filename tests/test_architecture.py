"""The folder layout is the architecture: check the dependency rules and the style rules in code.

- protocol/ imports neither sitl_plant nor ilc_gcs (it is the contract both sides import);
- sitl_plant/ imports from ilc_gcs only its optional attitude learning (ilc_gcs.learning's
  AttitudeLearner and IterationMemory); its attitude controller is its own (sitl_plant/attitude_law.py);
- ilc_gcs/ imports sitl_plant only in ilc_gcs/runner/ (the in-process runner flies our plant in-process),
  and the ground station's flight path (ilc-gcs fly) loads neither sitl_plant nor numba;
- start-up loads no more than it uses: the plant loads the learning library (and with it scipy.signal,
  about 1 s to import on a busy machine) only for --learn-attitude, and ilc-gcs fly loads matplotlib only
  to write --plots (about 0.6 s); measured on the shared machine: the plant's imports 2.6-3.1 s -> 0.9-1.2 s,
  the ground station's 3.0-3.5 s -> 2.1-2.4 s (session 7);
- ilc_gcs.learning imports no link, process or transport code (no pymavlink, no zenoh);
- each module of protocol/, sitl_plant/ and ilc_gcs/ opens with a docstring line saying what it is for;
- every public module-level function and class has a docstring (as python-control checks);
- no module is far over the 400-line guideline.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocol", "sitl_plant", "ilc_gcs")
# the one sanctioned crossing from the plant into the ground station's library: --learn-attitude
PLANT_MAY_IMPORT_FROM_GCS = ("ilc_gcs.learning.attitude_learner", "ilc_gcs.learning.memory")
GCS_MAY_IMPORT_PLANT_UNDER = ROOT / "ilc_gcs" / "runner"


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
def test_plant_imports_from_the_ground_station_only_its_attitude_learning(path):
    bad = {m for m in _imports(path)
           if m.split(".")[0] == "ilc_gcs" and m not in PLANT_MAY_IMPORT_FROM_GCS}
    assert not bad, f"{path.name} imports ground-station code {bad}"


@pytest.mark.parametrize("path", _modules("ilc_gcs"), ids=lambda p: str(p.relative_to(ROOT)))
def test_ground_station_imports_the_plant_only_in_its_runner(path):
    if GCS_MAY_IMPORT_PLANT_UNDER in path.parents:
        return
    bad = {m for m in _imports(path) if m.split(".")[0] in ("sitl_plant", "numba")}
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


def test_flying_loads_neither_the_plant_nor_numba():
    code = ("import sys, ilc_gcs.cli, ilc_gcs.fly.runner, ilc_gcs.fly.command; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sitl_plant', 'numba')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout


def _loaded(code: str, prefixes: tuple[str, ...]) -> list[str]:
    """The modules under ``prefixes`` loaded once ``code`` has run in a fresh interpreter."""
    probe = f"import sys\n{code}\nprint(sorted(m for m in sys.modules if m.startswith({prefixes!r})))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=120,
                         check=True)
    return eval(out.stdout.strip().splitlines()[-1])       # a printed list of str


def test_plant_loads_the_learning_library_only_for_learn_attitude():
    """A whole plant server (kernels, parameters, vehicle, a udpout link to a port nobody reads)."""
    build = ("import contextlib, io\n"
             "from sitl_plant.__main__ import build_parser, config_from_args\n"
             "from sitl_plant.server import PlantServer\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n"
             "    srv = PlantServer(config_from_args(build_parser().parse_args("
             "['--out', 'udpout:127.0.0.1:9', '--clock', 'lockstep', {args}])))\n"
             "    srv.links.close()")
    assert _loaded(build.format(args=""), ("ilc_gcs", "scipy.signal")) == []
    with_learning = _loaded(build.format(args="'--learn-attitude'"), ("ilc_gcs", "scipy.signal"))
    assert "ilc_gcs.learning.attitude_learner" in with_learning and "scipy.signal" in with_learning


def test_flying_loads_matplotlib_only_to_write_plots():
    assert _loaded("import ilc_gcs.cli, ilc_gcs.fly.command, ilc_gcs.fly.output", ("matplotlib",)) == []


@pytest.mark.parametrize("path", _modules("ilc_gcs/learning"), ids=lambda p: p.name)
def test_learning_library_is_plain(path):
    bad = {m for m in _imports(path)
           if m.split(".")[0] in ("pymavlink", "zenoh", "sitl_plant") or m.startswith(("ilc_gcs.link", "ilc_gcs.fly"))}
    assert not bad, f"{path.name} imports {bad}"


@pytest.mark.parametrize("path", [p for pkg in PACKAGES for p in _modules(pkg)],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_each_module_says_what_it_is_for(path):
    doc = ast.get_docstring(ast.parse(path.read_text()))
    assert doc and len(doc.splitlines()[0].split()) >= 4, \
        f"{path.relative_to(ROOT)}: no first docstring line saying what it is for"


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


@pytest.mark.parametrize("path", [p for pkg in PACKAGES for p in _modules(pkg)], ids=lambda p: str(p.relative_to(ROOT)))
def test_zenoh_sessions_are_configured_in_one_place(path):
    """Issue 11: every process opens its Zenoh session through protocol/zenoh_config.py (one builder)."""
    if path == ROOT / "protocol" / "zenoh_config.py":
        return
    calls = {f"{node.func.value.id}.{node.func.attr}" for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
             and isinstance(node.func.value, ast.Name) and node.func.value.id == "zenoh"}
    bad = calls & {"zenoh.Config", "zenoh.open"}
    assert not bad, f"{path.relative_to(ROOT)} calls {bad}: use protocol.zenoh_config.open_session"
