"""The animator's settings (saved in the .blend, per scene) and the running state (per session).

Scene.threediface (THREEDIFACE_SceneSettings): audio source, character, model, sampling
settings, the Regenerate Range fields, the take list's selection, the transcript and its
settings, and the word markers the transcript placed (app/transcript.py).
WindowManager.threediface_run (THREEDIFACE_RunState): whether a generation is running, its
progress and status line. Window-manager properties are never saved, so a file never opens
"still running".
"""
import os

import bpy

from .app import (MAX_SPAN_S, MAX_STRENGTH, TranscriptSettings, UserError, character_mapping, dials, emotion,
                  models_folder, reference_limits, sampler)
from .app import transcript as transcripts
from .app.scene import character_object
from .app.takes import activate_take_named, assigned_take


def _is_character_mesh(_settings, obj) -> bool:
    return obj.type == 'MESH' and obj.data.shape_keys is not None


def _is_armature(_settings, obj) -> bool:
    return obj.type == 'ARMATURE'


def _emotion_description(name: str) -> str:
    """The emotion's action units, e.g. 'Happy: AU 6 cheek raiser, AU 12 lip corner puller'."""
    units = [f"AU {au} {emotion.ACTION_UNITS[au]}" for au in emotion.PROTOTYPES[name]]
    return f"{name.title()}: " + (", ".join(units) if units else "speech alone, no emotion")


# Blender keeps only pointers to the strings of a dynamic enum: Python must hold the list.
_model_items: list[tuple] = []


def _model_enum_items(settings, _context):
    models = models_folder.installed_models()
    ids = [model.id for model in models]
    items = [(model.id, model.name, model.description, 'NONE', index) for index, model in enumerate(models)]
    if settings.model_id and settings.model_id not in ids and settings.model_id not in models_folder.RETIRED_MODEL_IDS:
        # A folder named by path (scripts, the batch command) or a model this machine lacks.
        if os.path.isabs(settings.model_id):
            label, icon = f"{os.path.basename(os.path.normpath(settings.model_id))} (folder)", 'FILE_FOLDER'
        else:
            label, icon = f"{settings.model_id} (not installed)", 'ERROR'
        items.append((settings.model_id, label, settings.model_id, icon, len(items)))
    if not items:
        items.append(("", "No model installed", "Install a model folder with a card.json", 'ERROR', 0))
    _model_items[:] = items
    return _model_items


def _get_model(settings) -> int:
    chosen = models_folder.RETIRED_MODEL_IDS.get(settings.model_id, settings.model_id)  # shown as its successor
    for identifier, _name, _description, _icon, number in _model_enum_items(settings, None):
        if identifier == chosen:
            return number
    return 0


def _set_model(settings, number: int) -> None:
    for identifier, _name, _description, _icon, item_number in _model_enum_items(settings, None):
        if item_number == number:
            settings.model_id = identifier
            return


def _get_take_index(settings) -> int:
    """The list's highlighted row is always the character's active take."""
    scene = settings.id_data
    action = assigned_take(character_object(scene, required=False))
    return bpy.data.actions.find(action.name) if action is not None else -1


def _set_take_index(settings, index: int) -> None:
    """Clicking a row activates that take (the same helper as the Activate Take operator)."""
    if not (0 <= index < len(bpy.data.actions)):
        return
    try:
        activate_take_named(settings.id_data, bpy.data.actions[index].name)
    except UserError as error:
        print(f"3DiFACE: {error}")  # a list click has no report area; the row simply stays


class THREEDIFACE_WordMarker(bpy.types.PropertyGroup):
    """A timeline marker the transcript placed, as placed (name: the word), so only ours are replaced."""
    frame: bpy.props.IntProperty(name="Frame")


def _mapping_row_changed(row, _context) -> None:
    try:
        character_mapping.rows_changed(row.id_data)
    except UserError as error:
        print(f"3DiFACE: {error}")  # a list edit has no report area; the stored mapping stays as it was


class THREEDIFACE_MappingRow(bpy.types.PropertyGroup):
    """One channel -> shape key pair of the character's key mapping (app/character_mapping.py)."""
    channel: bpy.props.StringProperty(name="Channel", description="The model's channel (or viseme)",
                                      update=_mapping_row_changed)
    key: bpy.props.StringProperty(name="Shape Key", description="The character's shape key it drives",
                                  update=_mapping_row_changed)
    gain: bpy.props.FloatProperty(name="Gain", description="Key value per unit of the channel", default=1.0,
                                  min=-100.0, max=100.0, update=_mapping_row_changed)
    viseme: bpy.props.BoolProperty(name="Viseme", description="Fed by the viseme retarget, not a channel")
    axis: bpy.props.EnumProperty(
        name="Target", description="A shape key, or one Euler rotation axis of a bone (radians per unit)",
        items=(('KEY', "Key", "A shape key"), ('rot_x', "Bone X", "The bone's X rotation"),
               ('rot_y', "Bone Y", "The bone's Y rotation"), ('rot_z', "Bone Z", "The bone's Z rotation")),
        default='KEY', update=_mapping_row_changed)


class THREEDIFACE_SceneSettings(bpy.types.PropertyGroup):
    audio_source: bpy.props.EnumProperty(
        name="Audio Source",
        description="Where the speech comes from",
        items=(
            ('STRIP', "Sound Strip", "A sound strip of the scene's sequencer: it plays and scrubs with the timeline, "
                                     "and its start frame and offset place the animation"),
            ('FILE', "File", "An audio file that starts at the scene's start frame"),
        ),
        default='STRIP',
    )
    audio_file: bpy.props.StringProperty(
        name="Audio File",
        description="Speech audio (wav, flac, ogg or mp3)",
        subtype='FILE_PATH',
    )
    sound_strip: bpy.props.StringProperty(
        name="Sound Strip",
        description="The sound strip to animate to; empty: the active sound strip, else the first unmuted one",
    )
    character: bpy.props.PointerProperty(
        name="Character",
        description="The mesh whose shape keys are animated (the demo head, a FLAME head or your own "
                    "character with matching shape keys)",
        type=bpy.types.Object,
        poll=_is_character_mesh,
    )
    armature: bpy.props.PointerProperty(
        name="Armature",
        description="The armature whose neck bone turns the head; empty: the mesh's Armature modifier or parent",
        type=bpy.types.Object,
        poll=_is_armature,
    )
    model_id: bpy.props.StringProperty(
        name="Model Id",
        description="The chosen model: 'default', an installed model's folder name, or a model folder path",
        default=models_folder.DEFAULT_MODEL_ID,
    )
    model: bpy.props.EnumProperty(
        name="Model",
        description="The model that turns speech into motion",
        items=_model_enum_items,
        get=_get_model,
        set=_set_model,
    )
    guidance: bpy.props.FloatProperty(
        name="Guidance",
        description="Guidance (the paper's scale s): below 1 gives more varied takes, 1 follows the audio most closely",
        default=sampler.SampleSettings.guidance, min=sampler.GUIDANCE_RANGE[0], max=sampler.GUIDANCE_RANGE[1],
        soft_max=sampler.GUIDANCE_SOFT_MAX, step=10,
    )
    steps: bpy.props.IntProperty(
        name="Steps",
        description="Denoising steps: more is slower and smoother",
        default=sampler.DEFAULT_STEPS, min=1, max=sampler.MAX_STEPS, soft_max=sampler.STEPS_SOFT_MAX,
    )
    seed: bpy.props.IntProperty(
        name="Seed",
        description="Random seed of the first take; take k uses seed + k, so a take can be made again",
        default=0, min=0, max=sampler.MAX_SEED,
    )
    takes: bpy.props.IntProperty(
        name="Takes",
        description="How many takes to make at once, each with its own seed",
        default=2, min=1, max=sampler.MAX_TAKES,
    )
    emotion: bpy.props.EnumProperty(
        name="Emotion",
        description="The emotion of the take (a model with emotions only); key it to change it over the timeline",
        items=[(name, name.title(), _emotion_description(name), i) for i, name in enumerate(emotion.EMOTIONS)],
        default=emotion.DEFAULT_EMOTION,
    )
    emotion_intensity: bpy.props.FloatProperty(
        name="Intensity",
        description="How strongly the emotion shows, 0 (none) to 1 (full); key it to fade an emotion in or out",
        default=emotion.DEFAULT_INTENSITY, min=emotion.INTENSITY_RANGE[0], max=emotion.INTENSITY_RANGE[1],
        step=5, subtype='FACTOR',
    )
    articulation: bpy.props.FloatProperty(
        name="Articulation",
        description="Lip and jaw motion: below 1 softer, above 1 exaggerated; closed lips stay closed",
        default=dials.Dials.articulation, min=dials.LIMITS["articulation"][0], max=dials.LIMITS["articulation"][1],
        step=5, subtype='FACTOR',
    )
    head_motion: bpy.props.FloatProperty(
        name="Head Motion",
        description="How far the head turns and nods: 0 holds it still, 1 moves it as the model does",
        default=dials.Dials.head_motion, min=dials.LIMITS["head_motion"][0], max=dials.LIMITS["head_motion"][1],
        soft_max=2.0, step=5,
    )
    blink_rate: bpy.props.FloatProperty(
        name="Blink Rate",
        description="Blinks a minute in the generated frames (people in conversation blink about 15-25 times); "
                    "never on a keyed frame",
        default=dials.DEFAULT_BLINK_RATE, min=dials.LIMITS["blink_rate"][0], max=dials.LIMITS["blink_rate"][1],
        step=100, precision=0,
    )
    blink_as_model: bpy.props.BoolProperty(
        name="Model's Blinks",
        description="Keep the blinks the model makes instead of setting a Blink Rate",
        default=dials.Dials.blink_rate is None,
    )
    offset_frames: bpy.props.FloatProperty(
        name="Offset",
        description="Move the motion later (above 0) or earlier (below 0) against the audio, in frames; "
                    "fractions of a frame work. Keys are still met exactly",
        default=dials.Dials.offset_frames, min=dials.LIMITS["offset_frames"][0], max=dials.LIMITS["offset_frames"][1],
        step=10, precision=2,
    )
    gaze: bpy.props.FloatProperty(
        name="Gaze",
        description="Eye movements (fixations, saccades, glances away, blinks with large shifts) and brow "
                    "raises on emphasis: 0 holds the eyes still, 1 moves them as people do when speaking",
        default=dials.Dials.gaze, min=dials.LIMITS["gaze"][0], max=dials.LIMITS["gaze"][1],
        step=5, subtype='FACTOR',
    )
    # Style from Reference (app/reference_style.py; the rules in engine/generation/reference_style.py)
    reference_style: bpy.props.BoolProperty(
        name="Style from Reference",
        description="Speak in the style of a few seconds of existing animation (a take, your keys, mocap): "
                    "no training; keys are still met exactly",
        default=False,
    )
    reference_source: bpy.props.EnumProperty(
        name="Reference",
        description="Where the reference animation comes from",
        items=(('ACTION', "Take or Action", "A take or action of the character (empty: what it plays now)"),
               ('FILE', "File", "A Live Link Face CSV or ARKit take JSON")),
        default='ACTION',
    )
    reference_action: bpy.props.PointerProperty(
        name="Reference Action",
        description="The take or action to take the style from; empty: the animation the character plays now",
        type=bpy.types.Action,
    )
    reference_file: bpy.props.StringProperty(
        name="Reference File",
        description="A Live Link Face CSV or ARKit take JSON to take the style from",
        subtype='FILE_PATH',
    )
    reference_whole: bpy.props.BoolProperty(
        name="Whole",
        description="Take the style from the whole action (its keyed frames) or file; off: from the frames below",
        default=True,
    )
    reference_first: bpy.props.IntProperty(
        name="Reference First",
        description="First frame of the reference (scene frames; for a file its rows, 0 the first)",
        default=1,
    )
    reference_last: bpy.props.IntProperty(
        name="Reference Last",
        description="Last frame of the reference, included",
        default=240,
    )
    reference_strength: bpy.props.FloatProperty(
        name="Strength",
        description="0 keeps the model's own style, 1 takes the reference's",
        default=reference_limits.DEFAULT_STRENGTH, min=reference_limits.STRENGTH_RANGE[0],
        max=reference_limits.STRENGTH_RANGE[1], subtype='FACTOR',
    )
    range_start: bpy.props.IntProperty(
        name="Range Start",
        description="First frame that Regenerate Range remakes (used when the scene has no preview range)",
        default=1,
    )
    range_end: bpy.props.IntProperty(
        name="Range End",
        description="Last frame that Regenerate Range remakes (used when the scene has no preview range)",
        default=48,
    )
    take_index: bpy.props.IntProperty(
        name="Active Take",
        description="The take assigned to the character; click a take to switch to it",
        get=_get_take_index,
        set=_set_take_index,
    )
    transcript: bpy.props.StringProperty(
        name="Transcript",
        description="What is said in the audio (English). Generate and Regenerate Range pin the lip closures "
                    "of P, B, M and the lip tuck of F, V at the times a forced alignment finds; your own keys "
                    "always win. Empty: the .txt beside the audio when that option is on, else no transcript",
    )
    transcript_source: bpy.props.EnumProperty(
        name="Source",
        description="Where the lip closures that Generate and Regenerate Range pin come from",
        items=(
            (transcripts.AUTOMATIC, "Automatic", "The Transcript field when it has text, else the .txt beside the audio "
             "(when that option is on), else the words recognised in the audio"),
            (transcripts.TYPED, "Typed or .txt Only", "The Transcript field, else the .txt beside the audio; without "
             "either, the audio alone"),
            (transcripts.RECOGNISE, "Recognise from Audio", "Always the words pocketsphinx recognises in the audio "
             "(once per audio file, then remembered); the field is left aside"),
            (transcripts.NO_TRANSCRIPT, "None", "The audio alone: nothing is pinned"),
        ),
        default=transcripts.AUTOMATIC,
    )
    recognition_confidence: bpy.props.FloatProperty(
        name="Recognition Confidence",
        description="Pin a recognised P, B or M from this word confidence up (or when the phonetic pass agrees); "
                    "0, measured best on real speech, pins every one the recogniser heard",
        default=transcripts.DEFAULT_RECOGNITION_CONFIDENCE, min=0.0, max=1.0, subtype='FACTOR',
    )
    transcript_beside_audio: bpy.props.BoolProperty(
        name="Use .txt Beside Audio",
        description="When the Transcript field is empty, read the transcript from the text file next to the "
                    "audio file with the same name (speech.wav: speech.txt), if there is one",
        default=True,
    )
    transcript_strength: bpy.props.FloatProperty(
        name="Strength",
        description="Share of each lip closure (and rounding) that the transcript pins: 1 shuts the lips fully",
        default=TranscriptSettings.strength, min=0.01, max=MAX_STRENGTH, subtype='FACTOR',
    )
    transcript_span: bpy.props.FloatProperty(
        name="Closure Span",
        description="Time pinned at the middle of each P, B, M, F, V (never longer than the sound, at least one "
                    "frame): longer spans close more surely but hold the lips shut into short vowels",
        default=TranscriptSettings.span_s, min=0.005, max=MAX_SPAN_S, precision=3, step=1, unit='TIME_ABSOLUTE',
    )
    transcript_rounding: bpy.props.BoolProperty(
        name="Pin Rounding",
        description="Also pin the lip rounding of the OO, OH and W sounds (UW, OW, W)",
        default=TranscriptSettings.rounding,
    )
    word_markers: bpy.props.BoolProperty(
        name="Word Markers",
        description="Mark each aligned word on the timeline where it starts. The next run with a transcript "
                    "replaces only these markers (yours, and ours you renamed or moved, stay); undo removes them",
        default=True,
    )
    word_marker_record: bpy.props.CollectionProperty(
        name="Word Marker Record",
        description="The timeline markers the transcript placed (name and frame as placed)",
        type=THREEDIFACE_WordMarker,
    )
    mapping_rows: bpy.props.CollectionProperty(
        name="Key Mapping", description="The character's key mapping being edited", type=THREEDIFACE_MappingRow)
    mapping_index: bpy.props.IntProperty(name="Mapping Row")
    mapping_of: bpy.props.StringProperty(name="Mapping Of", description="The mesh whose mapping the rows show")


class THREEDIFACE_RunState(bpy.types.PropertyGroup):
    running: bpy.props.BoolProperty(name="Running", default=False)
    progress: bpy.props.FloatProperty(name="Progress", default=0.0, min=0.0, max=1.0, subtype='FACTOR')
    status: bpy.props.StringProperty(name="Status")
    cancel_requested: bpy.props.BoolProperty(name="Cancel Requested", default=False)


classes = (THREEDIFACE_WordMarker, THREEDIFACE_MappingRow, THREEDIFACE_SceneSettings, THREEDIFACE_RunState)


def attach() -> None:
    """Hang the property groups on Scene and WindowManager (after their classes are registered)."""
    bpy.types.Scene.threediface = bpy.props.PointerProperty(type=THREEDIFACE_SceneSettings)
    bpy.types.WindowManager.threediface_run = bpy.props.PointerProperty(type=THREEDIFACE_RunState)


def detach() -> None:
    del bpy.types.WindowManager.threediface_run
    del bpy.types.Scene.threediface
    models_folder.forget_loaded_models()
