"""Transcript section: what is said, where it comes from, its settings, and what the active take got."""
import os

import bpy

from ..app import transcript
from ..app import UserError
from ..app.scene import audio_placement, character_object, settings_of
from ..app.takes import assigned_take
from ..app.takes import take_record
from .sidebar import SidebarSection


def _source_label(source: str | None) -> str:
    if source is None:
        return "No transcript: the takes come from the audio alone"
    if source == transcript.RECOGNISED_SOURCE:
        return "Recognises the words in the audio (audio only)"
    if source == transcript.FIELD_SOURCE:
        return "Uses the text above"
    return f"Uses {os.path.basename(source)} beside the audio"


class THREEDIFACE_PT_transcript(SidebarSection, bpy.types.Panel):
    bl_idname = "THREEDIFACE_PT_transcript"
    bl_label = "Transcript"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        settings = settings_of(scene)
        layout.prop(settings, "transcript_source")
        layout.prop(settings, "transcript", text="")
        layout.prop(settings, "transcript_beside_audio")
        try:
            audio_path = audio_placement(scene).path
        except UserError:
            audio_path = None  # the Audio section says why
        source = transcript.chosen_source(settings, audio_path)
        layout.label(text=_source_label(source), icon='INFO' if source is None else 'TEXT')
        if source is not None and transcript.pocketsphinx_missing():
            layout.label(text="Needs pocketsphinx: Install Dependencies in the preferences", icon='ERROR')

        column = layout.column(align=True)
        column.prop(settings, "transcript_strength")
        column.prop(settings, "transcript_span")
        if source == transcript.RECOGNISED_SOURCE:
            column.prop(settings, "recognition_confidence")
        row = layout.row()
        row.prop(settings, "transcript_rounding")
        row.prop(settings, "word_markers")

        take = assigned_take(character_object(scene, context.view_layer, required=False))
        lines = transcript.report_lines(take_record(take)) if take is not None else []
        recognised = transcript.recognised_text(scene, context.view_layer)
        if lines:
            box = layout.box()
            box.label(text=f"{take.name}:")
            for level, text in lines:
                box.label(text=text, icon='ERROR' if level == 'WARNING' else 'CHECKMARK')
            if recognised is not None:  # the automatic transcript, shown as such, ready to correct
                words, pinned = recognised
                box.label(text=f"Recognised: {words or '(no words)'}", icon='REC')
                box.label(text=f"{pinned} bilabial{'' if pinned == 1 else 's'} pinned from it")
                if words.strip():
                    box.operator("threediface.copy_recognised_text", icon='COPYDOWN')
        placed = len(settings.word_marker_record)
        if placed:
            layout.operator("threediface.clear_word_markers", text=f"Clear {placed} Word Markers", icon='MARKER')


classes = (THREEDIFACE_PT_transcript,)
