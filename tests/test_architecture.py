"""The package's shape: the layout printed in docs/architecture.md is the real tree, the import
graph has no cycle, the core imports no plugin, and imports inside functions are kept for
optional dependencies and start-up time only."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "fieldsdk"
DOCS = ROOT / "docs"

#: third-party packages that are optional extras (imported where they are used)
OPTIONAL = {"matplotlib", "mplsoccer", "pandas", "pyarrow", "kloppy", "rerun", "scipy", "ray", "tqdm", "rich"}
#: heavy packages a command imports only when it needs them, so ``fieldsdk --help`` starts fast
HEAVY = {"torch", "kornia", "cv2", "safetensors", "numpy", "pydantic"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _resolve(mod: str, node: ast.ImportFrom | ast.Import, name: str, is_pkg: bool) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = node.module or ""
    if node.level:
        parts = mod.split(".") if is_pkg else mod.split(".")[:-1]
        parts = parts[: len(parts) - (node.level - 1)]
        base = ".".join(parts + ([base] if base else []))
    # "from pkg import sub" imports pkg.sub where sub is a module
    return [base] + [f"{base}.{a.name}" for a in node.names]


def _imports(path: Path):
    """(imported module, top-level?, TYPE_CHECKING-only?) for each import in ``path``."""
    tree = ast.parse(path.read_text())
    mod, is_pkg = _module_name(path), path.name == "__init__.py"
    out = []

    def visit(node, in_func, in_tc):
        for child in ast.iter_child_nodes(node):
            f = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            tc = in_tc or (isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                for m in _resolve(mod, child, "", is_pkg):
                    out.append((m, not in_func, in_tc, child.lineno))
            visit(child, f, tc)

    visit(tree, False, False)
    return out


def _graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PKG.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for m, p in modules.items():
        for target, top, tc, _ in _imports(p):
            if top and not tc and target in modules and target != m:
                graph[m].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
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

    for v in sorted(graph):
        if v not in index:
            strong(v)
    return out


def _is_own_package(child: str, parent: str) -> bool:
    """A package's __init__ importing its own submodules is no cycle."""
    return child.startswith(parent + ".")


def test_no_import_cycles():
    graph = _graph()
    # a package importing its own submodules to re-export them is the normal shape: drop those edges
    for m in graph:
        graph[m] = {t for t in graph[m] if not _is_own_package(t, m) and not _is_own_package(m, t)}
    cycles = _cycles(graph)
    assert not cycles, "import cycles in fieldsdk: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_cycle_detector_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_imports_inside_functions_are_for_optional_dependencies_or_start_up():
    """Inside a function, fieldsdk imports only optional extras, or (in the CLI and the lazy
    public face) what keeps ``fieldsdk --help`` fast."""
    bad = []
    for p in PKG.rglob("*.py"):
        mod = _module_name(p)
        for target, top, tc, line in _imports(p):
            if top or tc:
                continue
            first = target.split(".")[0]
            if first in OPTIONAL:
                continue
            lazy_ok = mod == "fieldsdk" or mod.startswith("fieldsdk.cli")
            if lazy_ok and (first in HEAVY or first == "fieldsdk" or first in {"shutil", "importlib", "json"}):
                continue
            bad.append(f"{p.relative_to(ROOT)}:{line} imports {target} inside a function")
    assert not bad, "\n".join(sorted(set(bad)))


def test_the_core_imports_no_plugin_and_plugins_no_private_names():
    for p in PKG.rglob("*.py"):
        for target, *_ in _imports(p):
            assert not target.startswith("fieldsdk_plugins"), f"{p}: the core imports a plugin ({target})"
    for p in (ROOT / "plugins").rglob("*.py"):
        for target, *_ in _imports(p):
            if target.startswith("fieldsdk."):
                assert not any(part.startswith("_") for part in target.split(".")), f"{p}: private {target}"


def test_networks_import_torch_and_each_other_only():
    allowed = {"torch", "math", "typing", "dataclasses", "__future__", "collections", "functools"}
    for p in (PKG / "refiners" / "nets").glob("*.py"):
        for target, *_ in _imports(p):
            assert target.startswith("fieldsdk.refiners.nets") or target.split(".")[0] in allowed, \
                f"{p}: networks import {target}"


def test_the_layout_in_docs_is_the_real_tree():
    spec = importlib.util.spec_from_file_location("architecture_tree", DOCS / "hooks" / "architecture_tree.py")
    tree = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tree)
    page = (DOCS / "architecture.md").read_text()
    block = tree.extract_block(page)
    assert block is not None, "docs/architecture.md has no generated layout block"
    expected = tree.render(ROOT)
    assert block == expected, ("docs/architecture.md's layout is stale; regenerate it with "
                               "`python docs/hooks/architecture_tree.py --write`")


def test_no_merge_conflict_markers_in_the_tree():
    pattern = __import__("re").compile(r"^(<{7} |>{7} |={7}$)", __import__("re").M)
    files = [p for p in ROOT.iterdir() if p.is_file()]
    for top in ("fieldsdk", "plugins", "tests", "docs", "benchmarks", "examples", ".ci"):
        files += [p for p in (ROOT / top).rglob("*") if p.is_file()]
    bad = [str(p.relative_to(ROOT)) for p in files
           if p.suffix in {".py", ".md", ".toml", ".yml", ".txt", ".cfg", ""} and pattern.search(p.read_text(errors="replace"))]
    assert not bad, f"merge conflict markers in: {bad}"
