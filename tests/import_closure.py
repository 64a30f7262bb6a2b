"""The extension's modules as Python reaches them from its entry points, read from the source (ast).

Entry points: the package's `__init__.py` (what Blender imports), every module of operators/ and
panels/ (registration.collect_classes imports them by name), and the modules a root module's
SUBCOMMANDS table names as "module:function" (the batch command imports them when it runs).
Imports inside functions count: a lazy import still has to be in the zip.
"""
from __future__ import annotations

import ast
from pathlib import Path

ENTRY_FOLDERS = ("operators", "panels")
_SKIPPED = {"tests", "tools", "docs", "configs", "requirements", "out", "data", "build"}


def _module_name(relative: Path) -> str:
    parts = list(relative.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def package_modules(root: Path) -> dict[str, Path]:
    """Module name (relative to the package root; "" is the root) -> file, tests and tools left out."""
    modules = {}
    for path in root.rglob("*.py"):
        relative = path.relative_to(root)
        if relative.parts[0] in _SKIPPED or any(part.startswith(".") for part in relative.parts):
            continue
        modules[_module_name(relative)] = path
    return modules


def _absolute(module: str, is_package: bool, level: int, target: str | None) -> str:
    base = module.split(".") if module else []
    if not is_package:
        base = base[:-1]
    if level > 1:
        base = base[: len(base) - (level - 1)]
    return ".".join(base + ([target] if target else []))


def _subcommand_modules(tree: ast.Module) -> list[str]:
    """The "module:function" strings of a top-level SUBCOMMANDS = {...} table."""
    found = []
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "SUBCOMMANDS" for t in node.targets):
            for constant in ast.walk(node.value):
                if isinstance(constant, ast.Constant) and isinstance(constant.value, str) and ":" in constant.value:
                    found.append(constant.value.split(":")[0])
    return found


def imported_modules(root: Path, modules: dict[str, Path], module: str) -> set[str]:
    """The package's own modules that `module` imports (package-relative imports only: the
    extension never imports itself by absolute name)."""
    path = modules[module]
    is_package = path.name == "__init__.py"
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            target = _absolute(module, is_package, node.level, node.module)
            found.add(target)
            found.update(f"{target}.{alias.name}".lstrip(".") for alias in node.names
                         if f"{target}.{alias.name}".lstrip(".") in modules)
    if module == "" or "." not in module:
        found.update(_subcommand_modules(tree))
    return {name for name in found if name in modules}


def _parents(module: str) -> list[str]:
    parts = module.split(".")
    return [""] + [".".join(parts[:i]) for i in range(1, len(parts))]


def extension_closure(root: Path) -> set[Path]:
    """The files of every module the extension reaches, relative to `root`."""
    modules = package_modules(root)
    stack = [""] + [name for name in modules if name.split(".")[0] in ENTRY_FOLDERS]
    seen: set[str] = set()
    while stack:
        module = stack.pop()
        if module in seen:
            continue
        seen.add(module)
        stack.extend(_parents(module) if module else [])
        stack.extend(imported_modules(root, modules, module))
    return {modules[name].relative_to(root) for name in seen}
