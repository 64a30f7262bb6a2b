"""Add a FLAME head built from the user's own FLAME model file (.pkl 2020/2023 or .npz)."""
import bpy
from bpy_extras.io_utils import ImportHelper

from ..app import MAX_EXPRESSIONS, MAX_IDENTITY_SHAPES
from ..app.characters import add_flame_head
from .added_head import select_added_head
from .reporting import reports_user_errors


class THREEDIFACE_OT_add_flame_head(bpy.types.Operator, ImportHelper):
    bl_idname = "threediface.add_flame_head"
    bl_label = "Add FLAME Head"
    bl_description = ("Add a FLAME head from your FLAME model file at the 3D cursor: mesh with Shape, Exp "
                      "and driven Pose shape keys, skinned to root, neck, jaw and eye bones")
    bl_options = {'REGISTER', 'UNDO'}

    filter_glob: bpy.props.StringProperty(default="*.pkl;*.npz", options={'HIDDEN'})
    expressions: bpy.props.IntProperty(
        name="Expressions", description="Expression shape keys to add (Exp1..ExpK)",
        default=MAX_EXPRESSIONS, min=0, max=MAX_EXPRESSIONS)
    shapes: bpy.props.IntProperty(
        name="Identity Shapes", description="Identity shape keys to add (Shape1..ShapeN)",
        default=MAX_IDENTITY_SHAPES, min=0, max=MAX_IDENTITY_SHAPES)

    @classmethod
    def poll(cls, context):
        return context.mode == 'OBJECT'

    @reports_user_errors
    def execute(self, context):
        head, rig = add_flame_head(context, bpy.path.abspath(self.filepath), self.expressions, self.shapes,
                                   context.scene.cursor.location.copy())
        return select_added_head(self, context, head, rig)


classes = (THREEDIFACE_OT_add_flame_head,)
