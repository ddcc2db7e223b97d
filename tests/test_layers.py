"""The package's layers, top to bottom: cli -> api -> studies -> solvers -> analysis -> bvp ->
model / output -> kernels / scene -> linalg, data, _version. Every import (module level and
inside functions) runs downward or stays in its own layer."""
import ast
from pathlib import Path

DER = Path(__file__).resolve().parents[1] / "der"
LAYER = {"__main__": 10, "cli": 9, "api": 8, "studies": 7, "solvers": 6, "analysis": 5,
         "bvp": 4, "model": 3, "output": 3, "kernels": 1, "scene": 1,
         "linalg": 0, "data": 0, "_version": 0}
SIBLINGS = {frozenset({"model", "output"})}   # the same floor: output draws model states


def _imports():
    for f in DER.rglob("*.py"):
        rel = f.relative_to(DER).with_suffix("").parts
        here = rel[0] if rel[0] != "__init__" else ""
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for n in names:
                parts = n.split(".")
                if parts[0] == "der" and len(parts) > 1:
                    yield "/".join(rel), here, parts[1]


def test_every_import_runs_downward():
    bad = []
    for where, here, there in _imports():
        if not here or here == there:   # der/__init__.py re-exports the API lazily
            continue
        assert here in LAYER and there in LAYER, (where, here, there)
        if LAYER[there] > LAYER[here] or (LAYER[there] == LAYER[here]
                                          and frozenset({here, there}) not in SIBLINGS):
            bad.append(f"{where}: der.{here} imports der.{there}")
    assert not bad, "\n".join(bad)


def test_kernels_and_scene_import_nothing_above_them():
    for where, here, there in _imports():
        if here in ("kernels", "scene"):
            assert there in (here, "linalg", "data", "_version"), where


def _module_graph():
    """der's modules and, for each, the der modules it imports (module level and in functions):
    ``from der.a import b`` names the module der.a.b where there is one, else der.a."""
    mods = {}
    for f in DER.rglob("*.py"):
        parts = ("der",) + f.relative_to(DER).with_suffix("").parts
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    graph = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                graph[m] |= {a.name for a in node.names if a.name in mods}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    if sub in mods or node.module in mods:
                        graph[m].add(sub if sub in mods else node.module)
    return graph


def test_no_import_cycle():
    """No module of der reaches itself through its imports (module level or function level)."""
    graph = _module_graph()
    cycles = []
    for start in graph:
        stack, seen = [(start, (start,))], set()
        while stack:
            m, path = stack.pop()
            for nxt in graph[m]:
                if nxt == start:
                    cycles.append(" -> ".join(path + (nxt,)))
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + (nxt,)))
    assert not cycles, "\n".join(sorted(set(cycles))[:10])
