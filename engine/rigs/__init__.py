"""The animator's own character, as plain data (pure numpy, no bpy).

names.py      ARKit's 52 names in Apple's and the model's spelling; the name normalisation
              that matches a channel to a shape key spelled another way (one owner: the
              bridge's binding imports it from here)
conventions.py  presets of the naming conventions animators meet (Apple ARKit, _L/_R, Live
              Link PascalCase, Character Creator 3/4, Daz Genesis 8.1/9, Mixamo/Fuse) and the
              viseme sets (Oculus / Ready Player Me, VRM 0.x/1.0, Rhubarb / Preston Blair)
mapping.py    KeyMapping: model channel -> (shape key or bone channel, gain); automatic
              filling, JSON files, the lip-sync check, reading animator keys back
visemes.py    retargeting the model's ARKit channels to viseme weights (a box-constrained
              least-squares fit, vectorised over frames)
livelink.py   a take as Live Link Face CSV or JSON, and back

docs/characters.md describes the conventions, the file formats and what reads back exactly.
"""
