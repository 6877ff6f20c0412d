"""The package's floors: no import circle, and no module importing a floor above its own.

From the top down: the command line; the daemon and replay; the fleet tools and the
report; the sinks (live, metrics) and the pipeline; the controller; models and policies;
recording and sources; the configuration; the leaves. Only module-level imports count:
an import inside a function is a deliberate late binding (an optional extra, a heavy
module a command may not need), and is listed in LATE where it points upward.
"""

import ast
from pathlib import Path

import rams_daemon

ROOT = Path(rams_daemon.__file__).parent


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(p for p in parts if p != "__init__") or "__init__"


def _imports(path: Path, late: bool) -> set[str]:
    """The package's modules ``path`` imports (at module level, or inside functions with ``late``)."""
    tree = ast.parse(path.read_text())
    package = _module(path).split(".")[:-1] if path.name != "__init__.py" else _module(path).split(".")
    if _module(path) == "__init__":
        package = []
    nodes = list(ast.walk(tree)) if late else tree.body
    out = set()
    for node in nodes:
        if isinstance(node, ast.If):  # `if TYPE_CHECKING:` / version checks at module level
            continue
        if isinstance(node, ast.ImportFrom) and node.level:
            base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            target = ".".join([*base, *(node.module.split(".") if node.module else [])])
            for alias in node.names:
                full = f"{target}.{alias.name}" if target else alias.name
                out.add(full if (ROOT / (full.replace(".", "/") + ".py")).exists() else target)
    return {m for m in out if m}


def _graph(late: bool = False) -> dict[str, set[str]]:
    return {_module(p): _imports(p, late) for p in ROOT.rglob("*.py")}


def test_no_import_circle():
    graph = _graph()
    seen, stack, cycles = set(), [], []

    def visit(node):
        if node in stack:
            cycles.append(stack[stack.index(node) :] + [node])
            return
        if node in seen:
            return
        seen.add(node)
        stack.append(node)
        for nxt in graph.get(node, ()):
            if nxt in graph and nxt != node and not node.startswith(nxt + "."):  # a package's own __init__
                visit(nxt)
        stack.pop()

    for module in graph:
        visit(module)
    assert cycles == []


# what a floor must not import, at module level or inside a function, but for the late bindings listed
FORBIDDEN = {
    "config": ("models", "policies", "pipeline", "controller", "daemon", "recording", "sources", "report", "fleet"),
    "typedtoml": ("config",),
    "tiers": ("config",),
    "recording": ("report", "fleet", "replay", "daemon", "pipeline", "controller", "live", "metrics", "cli"),
    "report": ("fleet", "replay", "daemon", "cli", "live"),
    "controller": ("pipeline", "daemon", "replay", "report", "fleet", "recording"),
    "models": ("pipeline", "controller", "daemon", "recording", "report"),
    "policies": ("pipeline", "controller", "daemon", "recording", "report"),
    "sources": ("daemon", "pipeline", "controller", "recording", "report"),
}
LATE = {
    # report --scheduler / build_report(scheduler=...): the report hands its files to the fleet's Dask path
    ("report.cli", "fleet.distributed"),
    ("report.cli", "fleet.scheduler"),
}


def test_no_module_imports_a_floor_above_its_own():
    wrong = []
    for module, targets in _graph(late=True).items():
        for floor, above in FORBIDDEN.items():
            if module != floor and not module.startswith(floor + "."):
                continue
            for t in targets:
                if any(t == a or t.startswith(a + ".") for a in above) and (module, t) not in LATE:
                    wrong.append(f"{module} -> {t}")
    assert wrong == []
