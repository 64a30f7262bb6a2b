"""The longest audio read unless the caller allows more, in its own module because Blender reads
it at start-up (the Maximum Audio Length preference's default) and must not import soundfile then.

A file's header is checked against it before decoding (engine/speech/audio.py): a small file at a
low sample rate can otherwise expand to gigabytes at 16 kHz. Command line: --max-audio-minutes.
"""

MAX_AUDIO_SECONDS = 30 * 60
