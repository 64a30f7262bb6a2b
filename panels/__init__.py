"""Sidebar panels of the "3DiFACE" tab in the 3D View."""
from ..registration import collect_classes

# Panel modules, each exposing a `classes` tuple. Parents register before children: main_panel first.
SUBMODULES = (
    "main_panel",
    "audio_panel",
    "transcript_panel",
    "character_panel",
    "model_panel",
    "takes_panel",
    "style_panel",
)

classes = collect_classes(__name__, SUBMODULES)
