"""Add a FLAME head built from the user's own FLAME model file (.pkl 2020/2023 or .npz)."""
import bpy
from bpy_extras.io_utils import ImportHelper

from ..character.flame_head import build_flame_head, head_name_for
from ..engine.core.errors import UserError
from ..engine.flame.layout import MAX_EXPRESSIONS
from ..engine.flame.model import load_flame
from .added_head import select_added_head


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
        default=300, min=0, max=300)

    @classmethod
    def poll(cls, context):
        return context.mode == 'OBJECT'

    def execute(self, context):
        path = bpy.path.abspath(self.filepath)
        try:
            model = load_flame(path)  # before touching the scene: a refused file changes nothing
        except UserError as error:
            self.report({'ERROR'}, str(error))
            return {'CANCELLED'}
        head, rig = build_flame_head(context, model, n_expression=self.expressions, n_shape=self.shapes,
                                     name=head_name_for(path), location=context.scene.cursor.location.copy(),
                                     source=path)
        return select_added_head(self, context, head, rig)


classes = (THREEDIFACE_OT_add_flame_head,)
