"""Shared by the reliability tests (bad input, properties, files): the in-Blender prelude with a
fingerprint of everything a tool could change in a file, and test audio files.

The fingerprint covers every datablock collection's names, every action's f-curves (keys,
handles, key types) and ID properties, objects (type, parent, transforms, pose-bone rotations
and modes), shape-key values and slider ranges, action assignments (action and slot), and the
scene's frame, rate and 3DiFACE settings and sound strips.
"""
import re
from pathlib import Path

from snippets import SCENE_PRELUDE, run_snippet

# Defined inside every Blender snippet, after the scene prelude (snippets.py).
PRELUDE = SCENE_PRELUDE + r"""
import hashlib

def _digest(*arrays):
    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()

def action_fingerprint(action):
    bags = {}
    for slot in action.slots:
        bag = compat.channelbag_for_slot(action, slot)
        for fc in (bag.fcurves if bag is not None else []):
            fields = [fcurve_io.key_field(fc, name, np.float32, 2) for name in ("co", "handle_left", "handle_right")]
            fields += [fcurve_io.key_field(fc, name, np.int32) for name in ("type", "interpolation")]
            bags[f"{slot.identifier}|{fc.data_path}|{fc.array_index}"] = [_digest(*fields), fc.mute, fc.extrapolation]
    return {"fake_user": action.use_fake_user, "curves": bags, "props": sorted(action.keys()),
            "slots": sorted(s.identifier for s in action.slots), "library": bool(action.library)}

def _anim(id_block):
    anim = id_block.animation_data
    if anim is None:
        return None
    return [anim.action.name if anim.action else None, anim.action_slot.identifier if anim.action_slot else None]

def _transform(obj):
    return [round(v, 7) for v in (*obj.location, *obj.rotation_euler, *obj.rotation_quaternion, *obj.scale)]

def fingerprint():
    # Everything a tool could change in the file (see the module docstring). Animated values are
    # taken as the animation gives them on the current frame (undo re-evaluates the animation).
    scene = bpy.context.scene
    scene.frame_set(scene.frame_current)
    settings = scene.threediface
    collections = ("objects", "meshes", "armatures", "actions", "shape_keys", "sounds", "scenes", "cameras",
                   "images", "texts", "libraries", "collections", "materials")
    out = {"names": {c: sorted(i.name for i in getattr(bpy.data, c)) for c in collections}}
    out["actions"] = {a.name: action_fingerprint(a) for a in bpy.data.actions}
    out["objects"] = {o.name: [o.type, o.parent.name if o.parent else None, _transform(o), _anim(o),
                               {b.name: [b.rotation_mode, [round(v, 7) for v in (*b.rotation_quaternion, *b.rotation_euler, *b.rotation_axis_angle)]]
                                for b in (o.pose.bones if o.pose else [])}]
                      for o in bpy.data.objects}
    out["shape_keys"] = {k.name: [_anim(k), [[b.name, b.value, b.slider_min, b.slider_max, b.mute] for b in k.key_blocks]]
                         for k in bpy.data.shape_keys}
    out["scene"] = [scene.frame_start, scene.frame_end, scene.frame_current, scene.render.fps, scene.render.fps_base,
                    scene.use_preview_range, scene.frame_preview_start, scene.frame_preview_end]
    out["settings"] = {p.identifier: str(getattr(settings, p.identifier)) for p in settings.bl_rna.properties
                       if p.identifier not in ("rna_type", "name", "model", "take_index")}
    editor = scene.sequence_editor
    out["strips"] = sorted([s.name, s.type, s.frame_start, s.channel, getattr(s.sound, "filepath", None)]
                           for s in (editor.strips_all if editor else []))
    return out

def fingerprint_diff(before, after):
    # Where two fingerprints differ, briefly (for assertion messages).
    found = []
    for part in sorted(set(before) | set(after)):
        a, b = before.get(part), after.get(part)
        if isinstance(a, dict) and isinstance(b, dict):
            found += [f"{part}[{key!r}]: {str(a.get(key))[:300]} -> {str(b.get(key))[:300]}"
                      for key in sorted(set(a) | set(b), key=str) if a.get(key) != b.get(key)]
        elif a != b:
            found.append(f"{part}: {str(a)[:300]} -> {str(b)[:300]}")
    return "; ".join(found)[:3000]

def file_state(path):
    # Bytes and modification time of a file on disk (None when it does not exist).
    if not os.path.exists(path):
        return None
    with open(path, "rb") as handle:
        return [hashlib.sha1(handle.read()).hexdigest(), os.stat(path).st_mtime_ns]

def write_wav(path, seconds, rate=16000, channels=1, subtype="PCM_16", fmt=None, seed=0, silent=False):
    import soundfile
    n = max(1, int(round(seconds * rate)))
    t = np.arange(n) / rate
    mono = np.zeros(n, np.float32) if silent else ((np.sin(2 * np.pi * 3.0 * t) > 0) * 0.3 * np.sin(2 * np.pi * 180.0 * t)
                                                   + 0.02 * np.random.default_rng(seed).standard_normal(n)).astype(np.float32)
    data = np.stack([mono * (1.0 - 0.1 * c) for c in range(channels)], axis=1)
    soundfile.write(path, data, rate, subtype=subtype, format=fmt)
    return path

JAW = fcurve_io.shape_key_data_path("jawOpen")
NECK = fcurve_io.pose_bone_data_path("neck", "rotation_quaternion")
"""


def assert_one_sentence(message: str) -> None:
    """A user error as the extension must give it: one sentence ending in '.', no traceback."""
    assert message and "\n" not in message and "Traceback" not in message, message
    assert message.endswith(".") and not re.search(r"[.!?] +[A-Z]", message), message


def blender(code: str, tiny_model: Path | None, *, timeout: float = 300, env: dict | None = None, **names):
    """Run `code` after the prelude in a fresh sandboxed Blender; `names` become variables (repr'd)."""
    return run_snippet(PRELUDE, code, tiny_model, timeout=timeout, env=env, **names).result
