"""Learn Style's choices that the extension's UI needs at Blender start, without importing torch
(engine/learning/personalise.py, which uses them, does)."""

PARAM_GROUPS = ("style_out", "decoder", "all")  # which part of the face network fine-tunes
DEFAULT_STEPS = 600  # the most fine-tuning steps; early stopping usually ends sooner
