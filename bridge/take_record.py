"""The record every take carries (its action's "threediface" ID property), as one schema.

Three modules write parts of it: bridge/takes.py the take itself (when it was made, its frames,
its layout, what it replaced), app/generate.py the run's settings, app/transcript.py the
transcript's outcome. Readers get a TakeRecord (bridge.takes.take_record) instead of picking
keys out of the property. Plain Python, no bpy: ID pointers arrive as names.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

from ..engine.core.frame_range import FrameRange

TAKE_PROPERTY = "threediface"
ID_POINTER_KEYS = ("key", "armature", "parent", "replaced_key_action", "replaced_armature_action")
EXTRA_REPLACED = "replaced_extra_key_actions"  # the other meshes' (teeth, eyes) actions a take replaced
STATIC_POSE = "replaced_static_pose"  # the values its curves hid where no action was (bridge/static_pose.py)
RESERVED_KEYS = ID_POINTER_KEYS + ("serial", "start_frame", "fps", "frames", "layout",
                                   EXTRA_REPLACED, STATIC_POSE)  # set by the bridge only


@dataclass(frozen=True)
class TakeRecord:
    # the take itself (bridge/takes.py)
    serial: int = 0
    start_frame: float = 0.0
    fps: float = 0.0
    frames: int = 0
    layout: tuple[str, ...] = ()
    created: str = ""
    key: str | None = None
    armature: str | None = None
    parent: str | None = None  # the take a Regenerate Range started from
    replaced_key_action: str | None = None
    replaced_armature_action: str | None = None
    # the run that made it (app/generate.py)
    mode: str = ""
    seed: int | None = None
    guidance: float | None = None
    steps: int | None = None
    model: str = ""
    layout_kind: str = "arkit"
    audio: str = ""
    audio_start_frame: float | None = None
    range_start: int | None = None  # Regenerate Range: the frames remade
    range_end: int | None = None
    model_space: str | None = None  # a vertex-space model's take, fitted to a FLAME head
    flame_fit_frames: int | None = None
    flame_fit_rms_mm: float | None = None
    flame_fit_worst_mm: float | None = None
    # the dials (engine/generation/dials.py); None: a take made before they existed
    articulation: float | None = None
    head_motion: float | None = None
    blink_rate: float | str | None = None  # blinks a minute, or "model": the model's own
    offset_frames: float | None = None
    gaze: float | None = None
    # its Style from Reference (app/reference_style.py); "" : the model's own style
    reference: str = ""  # what the style was taken from: "action 'NAME' frames A-B" or "file 'PATH' ..."
    reference_seconds: float | None = None
    reference_strength: float | None = None
    # its transcript (app/transcript.py); transcript_used None: the run had none
    transcript_used: bool | None = None
    transcript_source: str = ""
    transcript_words: int = 0
    transcript_guessed: str = ""
    transcript_message: str = ""
    transcript_recognised: str | None = None  # speech recognition's automatic transcript
    transcript_pinned: int = 0  # speech recognition: bilabials pinned
    other: dict = field(default_factory=dict)  # keys that scripts or later versions added

    @classmethod
    def from_metadata(cls, info: dict) -> TakeRecord:
        known = {f.name for f in fields(cls)} - {"other"}
        given = {name: value for name, value in info.items() if name in known}
        if "layout" in given:
            given["layout"] = tuple(given["layout"])
        return cls(**given, other={name: value for name, value in info.items() if name not in known})

    def span(self) -> FrameRange:
        """The scene frames the take covers."""
        first = round(self.start_frame)
        return FrameRange(first, first + int(self.frames) - 1)
