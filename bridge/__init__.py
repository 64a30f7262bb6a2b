"""The one layer between bpy and the engine's plain arrays.

binding.py      which shape key / bone each channel of a model's layout drives
takes.py        writing a Motion as a new take (an Action), listing and switching takes, the
                all-or-nothing commit of a run's takes
take_record.py  the record every take carries, as one schema (TakeRecord; no bpy)
scene.py        the scene's frames and sampler settings as plain values (SceneSnapshot)
read.py         reading the current animation and the animator's keys (Constraints)
generated.py    telling the animator's keys from generated ones (also re-keyed generated keys)
audio_strip.py  the scene's sound strips: file path and the frame its audio starts on
fcurve_io.py    bulk key reads and writes (foreach_get / foreach_set)
rotations.py    neck rotation conversions for every bone rotation mode (numpy only)
action_compat.py  the small differences between Blender 4.5 and 5.0 slotted actions
flame_rig.py    a FLAME head's rig: pose-corrective drivers, the blendshape basis for fitting
demo_head.py    the demo head's Blender objects, built from character/'s pure geometry
flame_head.py   a FLAME head's Blender objects, built from the user's FLAME model file

It imports bpy, numpy, character/ and engine/ (never torch) and works on scene frames:
frame-rate conversion is the engine's job. It never imports app/ or the UI.
"""
