"""Operators for the optional Python packages: install them, check the compute device."""
import bpy

from ..app import dependencies
from ..preferences import addon_preferences
from .reporting import reports_user_errors


def _redraw_everywhere(context: bpy.types.Context) -> None:
    # The preferences window and every sidebar show the dependency status.
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            area.tag_redraw()


class THREEDIFACE_OT_install_dependencies(bpy.types.Operator):
    bl_idname = "threediface.install_dependencies"
    bl_label = "Install Dependencies"
    bl_description = ("Install PyTorch, soundfile, soxr and safetensors with Blender's own Python "
                      "into this extension's user folder (PyTorch downloads can reach a few GB "
                      "unless a local wheel folder or a CPU-only package index is set)")
    bl_options = {'REGISTER'}  # changes no Blender data, so nothing to undo

    packages: bpy.props.StringProperty(
        name="Packages",
        description="Requirements to install instead of the pinned set, separated by spaces: names "
                    "with optional extras and versions, such as transformers (for the wav2vec2 audio "
                    "encoder) or soxr>=0.5; options, paths and links are refused",
        options={'SKIP_SAVE'},
    )

    def _start(self, context) -> dependencies.PipInstall:
        prefs = addon_preferences(context)
        return dependencies.start_install(
            self.packages.split() or None,
            wheel_dir=bpy.path.abspath(prefs.wheel_dir) if prefs.wheel_dir else "",
            index_url=prefs.index_url.strip(),
        )

    @reports_user_errors
    def _finish(self, context, run: dependencies.PipInstall) -> set[str]:
        _redraw_everywhere(context)
        message = dependencies.finish_install(run)
        self.report({'INFO'}, message)
        return {'FINISHED'}

    @reports_user_errors
    def execute(self, context):
        # Scripts and background mode: the whole install, synchronously.
        run = self._start(context)
        run.wait()
        return self._finish(context, run)

    @reports_user_errors
    def invoke(self, context, event):
        # Interactive: pip runs in a child process, polled on a timer, so Blender stays responsive.
        self._run = self._start(context)
        self._timer = context.window_manager.event_timer_add(0.5, window=context.window)
        context.window_manager.modal_handler_add(self)
        _redraw_everywhere(context)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC':
            dependencies.cancel_install(self._run)
            context.window_manager.event_timer_remove(self._timer)
            _redraw_everywhere(context)
            self.report({'WARNING'}, "Installing dependencies was cancelled.")
            return {'CANCELLED'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        _redraw_everywhere(context)
        if self._run.poll() is None:
            return {'RUNNING_MODAL'}
        context.window_manager.event_timer_remove(self._timer)
        return self._finish(context, self._run)


class THREEDIFACE_OT_check_device(bpy.types.Operator):
    bl_idname = "threediface.check_device"
    bl_label = "Check Device"
    bl_description = ("Load PyTorch and show the compute device 3DiFACE would use "
                      "(CUDA, Apple MPS or CPU)")
    bl_options = {'REGISTER'}

    @reports_user_errors
    def execute(self, context):
        device = dependencies.check_compute_device()
        _redraw_everywhere(context)
        self.report({'INFO'}, f"3DiFACE computes on {device.kind}: {device.description}.")
        return {'FINISHED'}


classes = (THREEDIFACE_OT_install_dependencies, THREEDIFACE_OT_check_device)
