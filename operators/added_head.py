"""What the Add ... Head operators do once their head is built: select it and say so."""
import bpy


def select_added_head(operator: bpy.types.Operator, context: bpy.types.Context, head, rig) -> set[str]:
    """Make the new head the only selection and the active object, so it can be animated at once."""
    for obj in context.selected_objects:
        obj.select_set(False)
    rig.select_set(True)
    head.select_set(True)
    context.view_layer.objects.active = head
    operator.report({'INFO'}, f"Added {head.name} rigged by {rig.name}")
    return {'FINISHED'}
