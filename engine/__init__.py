"""3DiFACE engine: audio, diffusion models, sampling, training, metrics and file formats.

Pure Python (numpy, torch, soundfile). It never imports bpy, so it runs and is tested without
Blender and also from the command line (`python -m engine ...`). Import torch-heavy submodules
lazily: importing `engine` itself must stay cheap because Blender imports it at start-up.
"""
