"""The layer contract of the package: every import points down, no cycle, nothing private crosses.

:data:`LAYERS` lists the packages top to bottom (docs/architecture.md);
packages of one layer are independent of each other. :func:`check_layers`
reads every module's imports (the AST, so imports inside functions too) and
reports each breach; the planted tests show that it fails on one.
"""

import ast
import shutil
from pathlib import Path

import pytest

import shmp

#: Top to bottom. A module may import its own package and the packages of lower layers only.
LAYERS = (
    ("cli",),
    ("experiments",),
    ("outputs",),
    ("cnn", "srf"),
    ("model",),
    ("crf",),
    ("classify",),
    ("hmp",),
    ("sparse", "superpixels", "synthetic", "evaluation"),
    ("geometry",),
    ("io",),
    ("core",),
    ("resources",),
)
#: Imported inside functions, because shmp runs without them (optional extras).
OPTIONAL = frozenset({"torch", "dask", "distributed"})
#: Modules of the root package: ``shmp/__init__.py`` names the public API lazily, ``__main__`` runs the CLI.
ROOT_MODULES = {"shmp": None, "shmp.__main__": "cli"}

RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _modules(root: Path):
    for path in sorted(root.rglob("*.py")):
        parts = path.relative_to(root.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        yield name, path


def _targets(name: str, path: Path, node) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) pairs of one import statement, resolved to absolute."""
    if isinstance(node, ast.Import):
        return [(a.name, None) for a in node.names]
    base = node.module or ""
    if node.level:
        pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        pkg = pkg[: len(pkg) - node.level + 1]
        base = ".".join(pkg + ([node.module] if node.module else []))
    return [(base, a.name) for a in node.names]


def _top_level(tree) -> set[int]:
    """ids of the statements that run at import time (module body, inside if/try at module level)."""
    seen = set()

    def walk(body):
        for n in body:
            seen.add(id(n))
            for field in ("body", "orelse", "finalbody"):
                if isinstance(n, (ast.If, ast.Try)) and hasattr(n, field):
                    walk(getattr(n, field))
            for h in getattr(n, "handlers", []):
                walk(h.body)

    walk(tree.body)
    return seen


def check_layers(root: Path) -> list[str]:
    """Every breach of the contract in the package at ``root`` (a folder named ``shmp``), one line each."""
    problems = []
    graph = {}
    for name, path in _modules(root):
        tree = ast.parse(path.read_text(), filename=str(path))
        top = _top_level(tree)
        own = name.split(".")[1] if name.count(".") else None
        if name in ROOT_MODULES:
            own = ROOT_MODULES[name]
        graph[name] = set()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            where = f"{path.relative_to(root.parent)}:{node.lineno}"
            for mod, attr in _targets(name, path, node):
                first = mod.split(".")[0]
                if id(node) not in top and first not in OPTIONAL and name != "shmp":
                    problems.append(f"{where}: import of {mod} inside a function")
                if first != "shmp":
                    continue
                parts = mod.split(".")
                if len(parts) == 1:
                    if name != "shmp" and attr != "__version__":
                        problems.append(f"{where}: imports the root package ({attr})")
                    continue
                pkg = parts[1]
                if pkg not in RANK:
                    problems.append(f"{where}: {mod} is in no layer")
                    continue
                if own is not None and pkg != own:
                    if own not in RANK:
                        problems.append(f"{where}: {name} is in no layer")
                    elif RANK[pkg] <= RANK[own]:
                        kind = "a sibling" if RANK[pkg] == RANK[own] else "a higher layer"
                        problems.append(f"{where}: {own} imports {pkg}, {kind}")
                    private = [p for p in parts[2:] if p.startswith("_") and not p.startswith("__")]
                    if private or (attr and attr.startswith("_") and not attr.startswith("__")):
                        problems.append(f"{where}: private name {mod}{'.' + attr if attr else ''} crosses a package")
                if id(node) in top:
                    graph[name].add(_module_of(root, mod, attr))
    problems += [f"import cycle: {' -> '.join(c)}" for c in _cycles(graph)]
    return problems


def _module_of(root: Path, mod: str, attr: str | None) -> str:
    """``mod.attr`` when that names a module or package under ``root``'s parent, else ``mod``."""
    if attr:
        sub = root.parent / (mod + "." + attr).replace(".", "/")
        if sub.is_dir() or sub.with_suffix(".py").is_file():
            return f"{mod}.{attr}"
    return mod


def _cycles(graph: dict) -> list[list[str]]:
    """Cycles of module-level imports (each reported once, by its first module)."""
    out, state = [], {}

    def visit(n, stack):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if m not in graph:
                continue
            if state.get(m) == 1:
                out.append(stack[stack.index(m):] + [m])
            elif m not in state:
                visit(m, stack)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [])
    return out


PACKAGE = Path(shmp.__file__).parent


def test_every_package_has_a_layer():
    pkgs = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert pkgs == set(RANK), f"packages without a layer: {pkgs - set(RANK)}; layers without a package: {set(RANK) - pkgs}"


def test_the_package_keeps_the_contract():
    problems = check_layers(PACKAGE)
    assert not problems, "\n".join(problems)


@pytest.fixture
def planted(tmp_path):
    """A copy of the package's code (no package data), for planting a breach."""
    dst = tmp_path / "shmp"
    shutil.copytree(PACKAGE, dst, ignore=shutil.ignore_patterns("resources", "__pycache__"))
    (dst / "resources").mkdir()
    (dst / "resources" / "__init__.py").write_text("")
    assert check_layers(dst) == []
    return dst


def _plant(path: Path, code: str, at_end: bool = False):
    text = path.read_text()
    path.write_text(text + "\n" + code + "\n" if at_end else code + "\n" + text)


def test_a_planted_back_arrow_fails(planted):
    _plant(planted / "core" / "errors.py", "from shmp.cli import main")
    problems = check_layers(planted)
    assert any("core imports cli, a higher layer" in p for p in problems), problems


def test_a_planted_sibling_arrow_fails(planted):
    _plant(planted / "srf" / "__init__.py", "import shmp.cnn")
    assert any("srf imports cnn, a sibling" in p for p in check_layers(planted))


def test_an_import_inside_a_function_fails(planted):
    _plant(planted / "geometry" / "depth.py", "def f():\n    from shmp.io.frame import Frame\n    return Frame", at_end=True)
    assert any("inside a function" in p for p in check_layers(planted))


def test_a_private_name_crossing_a_package_fails(planted):
    _plant(planted / "hmp" / "encoder.py", "from shmp.sparse._omp_kernels import omp_block")
    assert any("private name" in p for p in check_layers(planted))


def test_a_cycle_inside_a_package_fails(planted):
    _plant(planted / "io" / "frame.py", "import shmp.io.dataset")
    assert any(p.startswith("import cycle") for p in check_layers(planted))
