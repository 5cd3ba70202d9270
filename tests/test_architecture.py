"""The package's shape, as the import statements show it: one-way layers, no circle, models know tensors only,
no import hidden in a function body (but a short allow-list), small modules. The layers and why each arrow is
allowed are in docs/architecture.md."""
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


# The layers, top of the pipeline first. A module may import its own package and any layer above its own, never one
# below (docs/architecture.md). The foundations import nothing of ours but each other.
FOUNDATIONS = ("config", "tokens", "paths", "geometry", "errors", "stage_timing")
LAYERS = ("foundations", "data", "models", "features", "decoding", "evaluation", "training", "experiments", "report",
          "jobs", "bench", "cli")

# Imports that stay inside a function, each with its reason (at most 15). Anything else is imported at the top of
# its module, so the import statements at the top show every dependency a module has.
FUNCTION_IMPORTS_ALLOWED = {
    ("crt_core.report.explorer", "ipywidgets"): "the explorer widget runs only inside Jupyter; importing ipywidgets "
                                                "elsewhere (the CLI, the tests) would load the widget stack for nothing",
    ("crt_core.report.explorer", "IPython.display"): "same: display() exists only in a notebook kernel",
}


def _layer(module: str) -> str:
    part = module.split(".")[1] if "." in module else ""
    return "foundations" if part in FOUNDATIONS else part


def upward_arrows(graph: dict[str, set[str]]) -> list[str]:
    """Every edge whose target lies in a lower layer than its source (LAYERS order), or outside the layers."""
    bad = []
    for src, dsts in sorted(graph.items()):
        for dst in sorted(dsts):
            a, b = _layer(src), _layer(dst)
            if a not in LAYERS or b not in LAYERS:
                bad.append(f"{src} -> {dst}: outside the layers")
            elif LAYERS.index(b) > LAYERS.index(a):
                bad.append(f"{src} ({a}) -> {dst} ({b}): points down the list")
    return bad


def function_level_imports() -> dict[tuple[str, str], int]:
    """(module, imported module) -> line, for every import statement inside a function body of crt_core."""
    found = {}
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import):
                        found.update({(_module_name(path), a.name): node.lineno for a in node.names})
                    elif isinstance(node, ast.ImportFrom):
                        found[(_module_name(path), "." * node.level + (node.module or ""))] = node.lineno
    return found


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


def test_layer_check_finds_a_planted_upward_arrow() -> None:
    assert upward_arrows({"crt_core.data.splits": {"crt_core.training.feeder"}}) == [
        "crt_core.data.splits (data) -> crt_core.training.feeder (training): points down the list"]
    assert upward_arrows({"crt_core.cli.commands": {"crt_core.data.splits", "crt_core.paths"}}) == []
    assert upward_arrows({"crt_core.loose": {"crt_core.paths"}}) == ["crt_core.loose -> crt_core.paths: outside the layers"]


def test_every_arrow_points_one_way_with_function_level_imports_counted() -> None:
    graph = _graph()
    assert "crt_core.evaluation.metrics" in graph["crt_core.training.validation"]     # the graph sees real edges
    assert upward_arrows(graph) == []


def test_the_top_level_holds_only_the_foundations_and_the_layers() -> None:
    modules = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__"}
    packages = {p.parent.name for p in PACKAGE.glob("*/__init__.py")}
    assert modules == set(FOUNDATIONS)
    assert packages == set(LAYERS) - {"foundations"}


def test_imports_inside_functions_are_only_the_allowed_ones() -> None:
    assert len(FUNCTION_IMPORTS_ALLOWED) <= 15 and all(FUNCTION_IMPORTS_ALLOWED.values())
    hidden = sorted(f"{m} imports {d} inside a function (line {line})"
                    for (m, d), line in function_level_imports().items() if (m, d) not in FUNCTION_IMPORTS_ALLOWED)
    assert hidden == []


def test_no_docstring_cites_a_document_users_do_not_have() -> None:
    cited = {str(p.relative_to(PACKAGE)): n + 1 for p in PACKAGE.rglob("*.py")
             for n, line in enumerate(p.read_text(encoding="utf-8").splitlines()) if "DESIGN" in line}
    assert cited == {}
    assert (PACKAGE.parent / "docs" / "architecture.md").is_file()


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
