"""The package's shape, as the import statements show it: no circle, models know tensors only, small modules."""
from __future__ import annotations

import ast
from pathlib import Path

import crt_core

PACKAGE = Path(crt_core.__file__).parent
MAX_LINES = 450


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every crt_core module that ``path`` imports, at module level or inside a function."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("crt_core")}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            if not base.startswith("crt_core"):
                continue
            for alias in node.names:          # ``from . import metrics`` imports a module, not a name
                candidate = f"{base}.{alias.name}"
                out.add(candidate if _is_module(candidate) else base)
    return out - {name}


def _is_module(dotted: str) -> bool:
    rel = Path(*dotted.split(".")[1:])
    return (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file()


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    # ``import crt_core.a.b`` also runs the package ``crt_core.a``; parents are not edges of the design.
    return {name: {m for m in _imports(path) if m in modules} for name, path in modules.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    found, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for nxt in sorted(graph[node]):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt] if nxt in stack else [node, nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for start in sorted(graph):
        if start not in state:
            visit(start, [start])
    return found


def test_cycle_finder_finds_a_planted_circle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_circle_of_imports() -> None:
    graph = _graph()
    assert "crt_core.data.validate" in graph["crt_core.data.loading"]   # the graph sees real edges
    assert _cycles(graph) == []


def test_models_import_nothing_from_data() -> None:
    graph = _graph()
    model_modules = [m for m in graph if m.startswith("crt_core.models")]
    assert model_modules
    offending = {m: sorted(d for d in graph[m] if d.startswith("crt_core.data")) for m in model_modules}
    assert {m: d for m, d in offending.items() if d} == {}



def test_no_module_is_too_long_to_read() -> None:
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert long == {}


def test_display_path_never_shows_a_machines_absolute_path(tmp_path):
    from crt_core.paths import display_path, project_root

    assert display_path(project_root() / "data" / "x") == "data/x"
    assert display_path("results/runs") == "results/runs"
    assert display_path("/opt/venv/lib/python3.11/site-packages/pycocoevalcap/spice/lib") == \
        "<site-packages>/pycocoevalcap/spice/lib"
