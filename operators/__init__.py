"""Operators: thin wrappers that gather settings, call one use case (app/), and report."""
from ..registration import collect_classes

# Operator modules, each exposing a `classes` tuple. Add a module with one line here.
SUBMODULES = (
    "dependencies",
    "demo_head",
    "flame_head",
    "audio",
    "character",
    "character_mapping",
    "generate",
    "transcript",
    "takes",
    "take_files",
    "learn_style",
)

classes = collect_classes(__name__, SUBMODULES)
