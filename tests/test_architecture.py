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


def _absolute_base(node: ast.ImportFrom, package: str) -> str:
    """The absolute module a ``from ... import`` reads from, a relative one resolved against ``package``."""
    base = node.module or ""
    if node.level:
        anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
        base = ".".join(anchor + ([base] if base else []))
    return base


def _imports(path: Path) -> set[str]:
    """Every crt_core module that ``path`` imports, at module level or inside a function."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("crt_core")}
        elif isinstance(node, ast.ImportFrom):
            base = _absolute_base(node, package)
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
FOUNDATIONS = ("config", "config_checks", "model_config", "tokens", "paths", "geometry", "errors", "stage_timing",
               "folders")
LAYERS = ("foundations", "data", "models", "features", "decoding", "evaluation", "training", "experiments", "report",
          "jobs", "bench", "cli")

# Imports that stay inside a function, each with its reason (at most 15). Anything else is imported at the top of
# its module, so the import statements at the top show every dependency a module has.
FUNCTION_IMPORTS_ALLOWED = {
    ("crt_core.report.figures.explorer", "ipywidgets"): "the explorer widget runs only inside Jupyter; importing "
                                                        "ipywidgets elsewhere (the CLI, the tests) would load the "
                                                        "widget stack for nothing",
    ("crt_core.report.figures.explorer", "IPython.display"): "same: display() exists only in a notebook kernel",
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


# ---- no private name crosses a module boundary; every search lives in decoding/ ----------------------------------
REPO = PACKAGE.parent
EXPERIMENT_SCRIPTS = REPO / "results" / "experiments"      # frozen records, scanned all the same
# A search function: one that turns a model's step into a sentence (decoding/search.py's beam_search, greedy_decode,
# sample_decode) or that chooses or re-searches among its beams by the spatial plan (plan_consistent_*).
SEARCH_NAME_PARTS = ("beam_search", "greedy_decode", "sample_decode", "plan_consistent")


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def private_imports(root: Path, paths) -> list[str]:
    """"file:line imports NAME from MODULE" for every import of a private name (leading underscore, not a dunder)
    of a crt_core module by another file: ``from crt_core.a import _x``, ``from . import _x``, ``import
    crt_core.a._b``. ``root`` holds the crt_core package; an alias (``import x as _x``) is not a private name."""
    bad = []
    for path in sorted(paths):
        rel = path.relative_to(root)
        parts = list(rel.with_suffix("").parts)
        own = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        package = own if path.name == "__init__.py" else own.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                base = _absolute_base(node, package)
                if not base.startswith("crt_core"):
                    continue
                names = [a.name for a in node.names if _private(a.name)]
                if any(_private(p) for p in base.split(".")):
                    names.append("the private module")
            elif isinstance(node, ast.Import):
                base = "crt_core"
                names = [a.name for a in node.names
                         if a.name.startswith("crt_core") and any(_private(p) for p in a.name.split("."))]
            else:
                continue
            bad += [f"{rel}:{node.lineno} imports {n} from {base}" for n in names]
    return bad


def search_functions_outside_decoding(root: Path) -> list[str]:
    """"file:line defines NAME" for every function or method of ``root``/crt_core outside crt_core/decoding/ whose
    name holds one of SEARCH_NAME_PARTS."""
    package = root / "crt_core"
    bad = []
    for path in sorted(package.rglob("*.py")):
        if package / "decoding" in path.parents:
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and \
                    any(part in node.name.lower() for part in SEARCH_NAME_PARTS):
                bad.append(f"{path.relative_to(root)}:{node.lineno} defines {node.name}")
    return bad


def _plant(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_private_import_check_finds_a_planted_one(tmp_path) -> None:
    _plant(tmp_path, {
        "crt_core/__init__.py": "",
        "crt_core/training/__init__.py": "",
        "crt_core/training/loop.py": ("from crt_core.report.figures.viz import _read_jsonl, read_jsonl\n"
                                      "from .feeder import store_batch as _store_batch\n"
                                      "from . import _hidden\n"
                                      "import crt_core.evaluation._java\n"),
        "crt_core/training/feeder.py": "from crt_core.config import MAX_LEN\nimport torch._C\n",
        "results/experiments/x/run.py": "from crt_core.experiments.rerank_study import _choose\n",
    })
    found = private_imports(tmp_path, list(tmp_path.rglob("*.py")))
    assert found == ["crt_core/training/loop.py:1 imports _read_jsonl from crt_core.report.figures.viz",
                     "crt_core/training/loop.py:3 imports _hidden from crt_core.training",
                     "crt_core/training/loop.py:4 imports crt_core.evaluation._java from crt_core",
                     "results/experiments/x/run.py:1 imports _choose from crt_core.experiments.rerank_study"]


def test_no_module_imports_a_private_name_of_another() -> None:
    scripts = list(EXPERIMENT_SCRIPTS.rglob("*.py"))
    assert scripts                                   # the experiment scripts are scanned too
    assert private_imports(REPO, list(PACKAGE.rglob("*.py")) + scripts) == []


def test_search_check_finds_a_planted_search_function(tmp_path) -> None:
    _plant(tmp_path, {
        "crt_core/decoding/search.py": "def beam_search(model, batch):\n    pass\n",
        "crt_core/training/planted.py": ("def beam_search(model, batch):\n    pass\n\n\n"
                                         "class Run:\n    def _plan_consistent_pass(self):\n        pass\n\n\n"
                                         "def train_step():\n    pass\n"),
        "crt_core/experiments/generate.py": "def my_greedy_decode(model):\n    pass\n",
    })
    assert search_functions_outside_decoding(tmp_path) == [
        "crt_core/experiments/generate.py:1 defines my_greedy_decode",
        "crt_core/training/planted.py:1 defines beam_search",
        "crt_core/training/planted.py:6 defines _plan_consistent_pass"]


def test_no_search_function_outside_decoding() -> None:
    assert search_functions_outside_decoding(REPO) == []
