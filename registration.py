"""Collecting the bpy classes of a package's submodules, in a fixed order."""
import importlib


def collect_classes(package: str, submodules: tuple[str, ...]) -> tuple[type, ...]:
    """Concatenate the `classes` tuples of `package.<name>` for each name, in the given order."""
    return tuple(
        cls
        for name in submodules
        for cls in importlib.import_module(f".{name}", package).classes
    )
