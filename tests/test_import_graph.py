"""No import circle among the project's files, nor between a file and a package folder (issue 36).

The graph is read from the source with `ast`, not by importing: every `import` / `from ... import`
anywhere in a file counts, the lazy ones inside functions and the `if TYPE_CHECKING:` ones included.
An edge goes to the module a statement names: `from a.b import c` -> `a.b.c` where `c` is a module
file or folder, else `a.b` (the folder's `__init__.py`), so a file that imports its own package's
`__init__`, which imports the file back, is a circle too. The parents of a dotted name are not
edges (`import a.b.c` runs `a/__init__.py`, but that alone is no circle worth refusing). In a folder
of scripts (benchmarks/, no __init__.py) a bare `import x` is the script x.py beside it.
"""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# folder -> the name it is imported under (pyproject.toml installs cli/ as rctad.cli, and so on)
PROJECT = {"rctad": "rctad", "cli": "rctad.cli", "corruptions": "rctad.corruptions",
           "reports": "rctad.reports", "benchmarks": "benchmarks"}


def module_files(roots: dict[Path, str]) -> dict[str, Path]:
    """Module name -> its file, for every .py under each root folder (mapped to its import name)."""
    out = {}
    for folder, name in roots.items():
        for path in sorted(folder.rglob("*.py")):
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join([name, *parts])] = path
    return out


def _imported(node: ast.AST, module: str, is_package: bool, known: set[str], siblings: dict[str, str]) -> list[str]:
    """The project modules one import statement names (empty for other statements / outside names);
    `siblings`: bare name -> module, for a script of a folder without __init__.py (`import x` there
    is its neighbour x.py, as `python benchmarks/y.py` puts benchmarks/ first on sys.path)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    elif isinstance(node, ast.ImportFrom):
        if node.level:
            package = module if is_package else module.rpartition(".")[0]
            for _ in range(node.level - 1):
                package = package.rpartition(".")[0]
            base = ".".join(p for p in (package, node.module) if p)
        else:
            base = node.module or ""
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
    else:
        return []
    return [n if n in known else siblings[n] for n in names if n in known or n in siblings]


def import_graph(roots: dict[Path, str]) -> dict[str, set[str]]:
    """Module -> the project modules it imports, read from the source of every file under `roots`."""
    files = module_files(roots)
    known = set(files)
    graph = {}
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_package = path.name == "__init__.py"
        siblings = {} if (path.parent / "__init__.py").is_file() else {
            p.stem: m for m, p in files.items() if p.parent == path.parent}
        graph[module] = {t for node in ast.walk(tree)
                         for t in _imported(node, module, is_package, known, siblings) if t != module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One circle (a -> ... -> a) per strongly connected group of modules that has one, sorted."""
    index, low, stack, on_stack, groups = {}, {}, [], set(), []

    def visit(v: str) -> None:   # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = set()
            while not group or group_top != v:
                group_top = stack.pop()
                on_stack.discard(group_top)
                group.add(group_top)
            if len(group) > 1:
                groups.append(group)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(_circle(graph, g) for g in groups)


def _circle(graph: dict[str, set[str]], group: set[str]) -> list[str]:
    """The shortest path from the group's first module back to itself, inside the group."""
    start = min(group)
    paths, seen = [[start]], {start}
    while paths:
        path = paths.pop(0)
        for w in sorted(graph[path[-1]] & group):
            if w == start:
                return path + [start]
            if w not in seen:
                seen.add(w)
                paths.append(path + [w])
    raise AssertionError(f"no circle in a strongly connected group {group}")


def test_the_project_has_no_import_circle():
    graph = import_graph({ROOT / folder: name for folder, name in PROJECT.items()})
    assert len(graph) > 200 and "rctad.cli.app" in graph and "rctad.corruptions.registry" in graph
    found = cycles(graph)
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def _package(tmp_path: Path, files: dict[str, str]) -> dict[str, set[str]]:
    for rel, text in files.items():
        (tmp_path / "pkg" / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / "pkg" / rel).write_text(text)
    return import_graph({tmp_path / "pkg": "pkg"})


def test_a_lazy_import_inside_a_function_closes_a_circle(tmp_path):
    graph = _package(tmp_path, {"__init__.py": "", "a.py": "import pkg.b\n",
                                "b.py": "def f():\n    from pkg.a import g\n    return g\n"})
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.a"}
    assert cycles(graph) == [["pkg.a", "pkg.b", "pkg.a"]]


def test_a_file_importing_its_package_that_imports_it_back_is_a_circle(tmp_path):
    graph = _package(tmp_path, {"__init__.py": "from .sub import thing\n", "sub/__init__.py": "",
                                "sub/thing.py": "from pkg import other\n", "other.py": "x = 1\n"})
    assert graph["pkg"] == {"pkg.sub.thing"}          # `from .sub import thing`: thing is a module
    assert graph["pkg.sub.thing"] == {"pkg.other"}    # `from pkg import other`: other is a module
    assert cycles(graph) == []
    (tmp_path / "pkg" / "sub" / "thing.py").write_text("from pkg import VALUE\n")   # a name in pkg/__init__
    assert cycles(import_graph({tmp_path / "pkg": "pkg"})) == [["pkg", "pkg.sub.thing", "pkg"]]


def test_relative_imports_resolve_from_the_file_and_from_the_package(tmp_path):
    graph = _package(tmp_path, {"__init__.py": "from . import a\n", "a.py": "from .sub.c import f\n",
                                "sub/__init__.py": "from ..a import g\nfrom .c import f\n",
                                "sub/c.py": "import os\nfrom .. import a\n"})
    assert graph == {"pkg": {"pkg.a"}, "pkg.a": {"pkg.sub.c"}, "pkg.sub": {"pkg.a", "pkg.sub.c"},
                     "pkg.sub.c": {"pkg.a"}}
    assert cycles(graph) == [["pkg.a", "pkg.sub.c", "pkg.a"]]


def test_scripts_of_a_folder_without_init_import_each_other_by_bare_name(tmp_path):
    graph = _package(tmp_path, {"run.py": "import helper\nimport os\n", "helper.py": "from run import main\n"})
    assert graph == {"pkg.run": {"pkg.helper"}, "pkg.helper": {"pkg.run"}}
    assert cycles(graph) == [["pkg.helper", "pkg.run", "pkg.helper"]]


def test_a_three_module_circle_is_named_in_order_and_an_acyclic_graph_passes():
    assert cycles({"x": {"y"}, "y": {"z"}, "z": {"x"}, "w": {"x"}}) == [["x", "y", "z", "x"]]
    assert cycles({"x": {"y", "z"}, "y": {"z"}, "z": set()}) == []
