"""The progress bar and Cancel button of a running generation (drawn at the top of the tab)."""
import bpy


def draw_progress(layout: bpy.types.UILayout, context: bpy.types.Context) -> bool:
    """Draw the running generation's progress; False (nothing drawn) when none runs."""
    state = context.window_manager.threediface_run
    if not state.running:
        return False
    row = layout.row(align=True)
    row.progress(factor=state.progress, type='BAR', text=state.status or "Generating…")
    row.operator("threediface.cancel_generation", text="", icon='CANCEL')
    layout.label(text="Esc or the button cancels; nothing changes until it finishes.", icon='INFO')
    return True
