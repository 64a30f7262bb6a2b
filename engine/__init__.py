"""3DiFACE engine: audio in, animation curves out, and the training behind it; grouped by concern:

core/        errors, channel layouts, motion arrays, frame timing and ranges, safe paths, pickles, npz
speech/      the audio front end, phones, letter-to-sound, alignment, recognition, transcript constraints
models/      audio encoders, the 1-D U-Net, the talking-head model, checkpoints and model cards
generation/  sampler settings, diffusion schedule, the guided sampler, key easing, seams, edit dials, the pipeline
flame/       the FLAME head model, its channel layout, fitting and driving it
rigs/        the animator's character as plain data: name matching, presets, visemes, Live Link
learning/    training, augmentation, reference recordings, personalisation
research/    dataset loaders, paper evaluation and metrics (not shipped in the extension zip)
command_line/  `python -m engine ...` (not shipped)

Pure Python (numpy, torch, soundfile). It never imports bpy, so it runs and is tested without
Blender and also from the command line (`python -m engine ...`). Import torch-heavy submodules
lazily: importing `engine` itself must stay cheap because Blender imports it at start-up.
"""
