"""The extension's use cases: plan a run from the scene, run it, write takes, learn a style, the
models folder, transcripts, previews, dependencies. The UI (operators/, panels/, the root
modules) imports only this package; it reads and writes the scene through bridge/ and computes
with engine/.
"""
