"""The layers import one way (docs/ARCHITECTURE.md): UI -> app -> bridge -> character -> engine,
each also within itself, panels never import operators, and the pure layers never import bpy."""
import ast
from pathlib import Path

from import_closure import imported_modules, package_modules

REPO_ROOT = Path(__file__).resolve().parents[2]
ALLOWED = {
    "ui": {"ui", "app"},
    "app": {"app", "bridge", "character", "engine"},
    "bridge": {"bridge", "character", "engine"},
    "character": {"character", "engine"},
    "engine": {"engine"},
}
BPY_FREE = ("engine", "character", "app.planning", "app.extension")


def layer(module: str) -> str:
    top = module.split(".")[0]
    return top if top in ALLOWED else "ui"  # the root modules, operators/ and panels/


def test_no_module_imports_upward_or_sideways():
    modules = package_modules(REPO_ROOT)
    wrong = sorted(f"{module or '__init__'} -> {target}" for module in modules
                   for target in imported_modules(REPO_ROOT, modules, module)
                   if layer(target) not in ALLOWED[layer(module)]
                   or (module.startswith("panels") and target.startswith("operators")))
    assert wrong == []


def test_the_pure_layers_never_import_bpy():
    modules = package_modules(REPO_ROOT)
    with_bpy = []
    for module, path in modules.items():
        if module == BPY_FREE[0] or module.startswith(BPY_FREE):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            names = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                     for alias in node.names}
            names |= {node.module.split(".")[0] for node in ast.walk(tree)
                      if isinstance(node, ast.ImportFrom) and node.module and not node.level}
            if names & {"bpy", "mathutils", "bpy_extras"}:
                with_bpy.append(module)
    assert with_bpy == []
