"""The master's layers import downwards only, and no two modules import each other.

Layers, bottom up (``docs/contributing.md`` and CONTRIBUTING.md say the same):

    engine  ->  build  ->  app  ->  faults  ->  ensemble, hil  ->  calibrate, dashboard  ->  cli

A module may import its own package and any lower layer, never a higher one or a package of
its own layer (``ensemble`` and ``hil`` know nothing of each other, nor do ``calibrate`` and
``dashboard``). Every import counts:
module level, inside functions, ``TYPE_CHECKING`` blocks. The FMU side (``crane_fmu``,
``wind_fmu``, ``crane_cosim_fmi``) sits below everything and is imported by no module of the
master but the build (``test_layers.py`` checks that in a real process); ``crane_drives``, the
drive profiles, is shared by both sides.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = {"engine": 0, "build": 1, "app": 2, "faults": 3, "ensemble": 4, "hil": 4,
          "calibrate": 5, "dashboard": 5, "cli": 6}
PACKAGE = "crane_cosim"
#: packages the FMUs bundle: a master that imported one would make the FMUs it loads later run
#: its copy. ``crane_drives`` (the drive profiles) is shared by design; ``build`` reads the
#: variable tables of ``crane_cosim_fmi`` in the build's own process.
FMU_SIDE = {"crane_fmu", "wind_fmu", "crane_cosim_fmi", "cranewind_fmu"}
ALLOWED_FMU_SIDE = {("build", "crane_cosim_fmi")}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, name: str) -> list[tuple[int, str]]:
    """Every module ``name`` imports (absolute names), with the line."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    here = name.split(".") if is_pkg else name.split(".")[:-1]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            # ``from . import x`` and ``from .pkg import mod`` may name modules
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
    return out


def check(root: Path, package: str = PACKAGE, layers=None) -> list[str]:
    """The layer rule's violations and the import cycles under ``root/package``."""
    layers = LAYERS if layers is None else layers
    files = {_module_name(p, root): p for p in sorted((root / package).rglob("*.py"))}
    problems, graph = [], {}
    for name, path in files.items():
        parts = name.split(".")
        own = parts[1] if len(parts) > 1 else None
        graph[name] = set()
        for line, target in _imports(path, name):
            tparts = target.split(".")
            if tparts[0] in FMU_SIDE and (own, tparts[0]) not in ALLOWED_FMU_SIDE:
                problems.append(f"{path.relative_to(root)}:{line}: the master imports the "
                                f"FMU side ({target})")
                continue
            if tparts[0] != package:
                continue
            if target in files:
                graph[name].add(target)
            if own is None or len(tparts) < 2 or tparts[1] == own:
                continue                          # the top-level facade; its own package
            if own not in layers or tparts[1] not in layers:
                continue
            if layers[tparts[1]] >= layers[own]:
                problems.append(f"{path.relative_to(root)}:{line}: {own} (layer "
                                f"{layers[own]}) imports {target} (layer {layers[tparts[1]]})")
    problems += [f"import cycle: {' -> '.join(c)}" for c in _cycles(graph)]
    return problems


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each as a cycle
    through its members. A package's ``__init__`` re-exporting its own modules is no cycle:
    edges from a package to its submodules are left out."""
    g = {m: {t for t in ts if not t.startswith(m + ".")} for m, ts in graph.items()}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_master_imports_downwards_only_and_has_no_cycle():
    assert (ROOT / PACKAGE).is_dir()
    problems = check(ROOT)
    assert not problems, "\n".join(problems)


def test_every_package_of_the_master_has_a_layer():
    pkgs = {p.name for p in (ROOT / PACKAGE).iterdir()
            if p.is_dir() and (p / "__init__.py").is_file()}
    assert pkgs == set(LAYERS), pkgs ^ set(LAYERS)


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        f = tmp_path / PACKAGE / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


@pytest.mark.parametrize("files, found", [
    # a function body of the engine reaching up into the application
    ({"engine/__init__.py": "", "engine/x.py": "def f():\n    from ..app.run import run\n",
      "app/__init__.py": "", "app/run.py": "run = 1\n"}, "engine (layer 0) imports"),
    # an absolute import of the CLI from a capability
    ({"hil/__init__.py": "", "hil/b.py": "import crane_cosim.cli\n",
      "cli/__init__.py": ""}, "hil (layer 4) imports crane_cosim.cli"),
    # two packages of one layer
    ({"hil/__init__.py": "from ..ensemble import engine\n", "ensemble/__init__.py": "",
      "ensemble/engine.py": ""}, "hil (layer 4) imports crane_cosim.ensemble"),
    # a cycle inside one package
    ({"app/__init__.py": "", "app/a.py": "from .b import y\nx = 1\n",
      "app/b.py": "def g():\n    from .a import x\ny = 2\n"}, "import cycle"),
    # the master importing a package its FMUs bundle
    ({"app/__init__.py": "", "app/a.py": "import crane_fmu\n"}, "imports the FMU side"),
])
def test_the_check_finds_a_deliberate_upward_import(tmp_path, files, found):
    """The same check on a small tree with one planted violation: it must report it (so the
    test above cannot pass by finding nothing)."""
    problems = check(_tree(tmp_path, files))
    assert any(found in p for p in problems), problems


def test_the_check_accepts_a_downward_tree(tmp_path):
    root = _tree(tmp_path, {"engine/__init__.py": "", "engine/x.py": "import math\n",
                            "app/__init__.py": "", "app/run.py": "from ..engine.x import math\n",
                            "cli/__init__.py": "from ..app import run\nfrom . import sub\n",
                            "cli/sub.py": "from ..app.run import math\n"})
    assert check(root) == []
