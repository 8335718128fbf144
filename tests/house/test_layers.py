"""The import graph: layers point one way and modules form no cycle.

enclose_env (0) <- baselines (1) <- agents (2) <- enclose_cli (3). Every import statement of every
module is read with ``ast`` (imports inside functions and ``if TYPE_CHECKING`` blocks included, since a
lazy import is still a dependency) and resolved to a module of the project; none may name a package
of a higher layer, and the module graph must have no cycle.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = {"enclose_env": 0, "baselines": 1, "agents": 2, "enclose_cli": 3}


def _modules() -> dict[str, Path]:
    mods = {}
    for pkg in LAYERS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The longest project module that ``name`` is or lies in (``a.b.c`` -> ``a.b`` if that is a module)."""
    parts = name.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in MODULES:
            return cand
        parts.pop()
    return None


def imports_of(module: str) -> list[tuple[str, int]]:
    """(project module imported, line) for every import in ``module``'s source."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            # ``from pkg import sub`` may name a submodule: count it, else the package itself
            names = [f"{prefix}.{a.name}" if _resolve(f"{prefix}.{a.name}") == f"{prefix}.{a.name}" else prefix
                     for a in node.names]
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            # importlib.import_module("x.y") with a literal name (lazy registries)
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
        for n in names:
            target = _resolve(n)
            if target and target != module:
                out.append((target, node.lineno))
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def test_the_graph_sees_every_package_and_known_edges():
    # the parser is only as good as what it finds: known downward edges must be there
    assert {m.split(".")[0] for m in MODULES} == set(LAYERS)
    assert "enclose_env.core" in {t for t, _ in GRAPH["enclose_env.envs.vec_env"]}
    assert "enclose_env.envs.parallel_env" in {t for t, _ in GRAPH["enclose_env.envs.enclose_v0"]}
    # a lazy import inside a function is found too
    assert "enclose_env.envs.vec_env" in {t for t, _ in GRAPH["enclose_env.envs.enclose_v0"]}


@pytest.mark.parametrize("module", sorted(MODULES))
def test_no_import_points_up_the_layers(module):
    layer = LAYERS[module.split(".")[0]]
    up = [(t, line) for t, line in GRAPH[module] if LAYERS[t.split(".")[0]] > layer]
    assert not up, f"{module} (layer {layer}) imports {up} from a higher layer"


def test_no_cycle_between_modules():
    # a package's __init__ re-exporting its own submodules is not a dependency cycle of the code
    edges = {m: {t for t, _ in deps if not (m == t.rpartition(".")[0] and MODULES[m].name == "__init__.py")}
             for m, deps in GRAPH.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for t in sorted(edges[m]):
            if state.get(t) == 1:
                cycle = stack[stack.index(t):] + [t]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)


#: the test folder of each layer: a layer's tests import nothing from a higher layer
TEST_FOLDERS = {"env": 0, "baselines": 1, "agents": 2, "cli": 3}


def _test_imports(path: Path) -> list[tuple[str, int]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, node.lineno))
    return [(n, line) for n, line in out if n.split(".")[0] in LAYERS]


def test_tests_live_in_the_folder_of_their_layer():
    loose = sorted(p.name for p in (ROOT / "tests").glob("test_*.py"))
    assert not loose, f"tests outside a layer folder: {loose}"
    for folder in TEST_FOLDERS:
        assert list((ROOT / "tests" / folder).glob("test_*.py")), f"tests/{folder} holds no test"


@pytest.mark.parametrize("path", sorted(p for f in TEST_FOLDERS for p in (ROOT / "tests" / f).glob("test_*.py")),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_layers_tests_import_no_higher_layer(path):
    layer = TEST_FOLDERS[path.parent.name]
    up = [(n, line) for n, line in _test_imports(path) if LAYERS[n.split(".")[0]] > layer]
    assert not up, f"{path.relative_to(ROOT)} (layer {layer}) imports {up}; move the test to the folder of that layer"
