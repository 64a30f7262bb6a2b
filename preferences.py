"""Extension preferences: which optional packages are present, the compute device, the installer."""
import bpy

from .app import dependencies, user_preferences


def addon_preferences(context: bpy.types.Context) -> "THREEDIFACE_AddonPreferences":
    return context.preferences.addons[__package__].preferences


def draw_dependency_status(layout: bpy.types.UILayout, *, details: bool) -> None:
    """The dependency report, shared by the preferences (details) and the sidebar panel (summary)."""
    run = dependencies.running_install()
    if run is not None:
        layout.label(text="Installing dependencies (Esc cancels)…", icon='SORTTIME')
        layout.label(text=run.last_line()[:90])
        return
    report = dependencies.dependency_report()
    if details:
        column = layout.column(align=True)
        for status in report:
            row = column.row()
            row.label(text=status.dependency.import_name,
                      icon='CHECKMARK' if status.present else 'ERROR')
            where = ", extension folder" if status.in_extension_folder else ""
            row.label(text=f"{status.version}{where}" if status.present else "missing")
            row.label(text=status.dependency.purpose)
    missing = [status.dependency.import_name for status in report
               if not status.present and not status.dependency.optional]
    if missing:
        layout.label(text="Missing: " + ", ".join(missing), icon='ERROR')
        layout.operator("threediface.install_dependencies", icon='IMPORT')
        return
    device = dependencies.checked_compute_device()
    row = layout.row()
    if device is None:
        row.label(text="Compute device: not checked yet", icon='QUESTION')
    else:
        row.label(text=f"Compute device: {device.kind} ({device.description})", icon='CHECKMARK')
    row.operator("threediface.check_device", icon='FILE_REFRESH')


class THREEDIFACE_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    wheel_dir: bpy.props.StringProperty(
        name="Local Wheel Folder",
        description="Install from this folder of wheel files instead of downloading (works offline); "
                    "anything else in it, source archives included, is skipped and never built",
        subtype='DIR_PATH',
    )
    index_url: bpy.props.StringProperty(
        name="Package Index",
        description="Download from this https package index instead of PyPI when online access is allowed "
                    "(for example a CPU-only PyTorch index, which is much smaller)",
    )

    cpu_threads: bpy.props.IntProperty(
        name="CPU Threads",
        description=("Threads the engine uses when it computes on the CPU (0: PyTorch's own setting, one per "
                     "core). One measured fastest: the networks are small, so more threads mostly wait"),
        default=user_preferences.DEFAULT_CPU_THREADS, min=0, max=256,
    )
    max_audio_minutes: bpy.props.FloatProperty(
        name="Maximum Audio Length",
        description=("Longer audio (in minutes) is refused before it is decoded: an hour of speech takes "
                     "minutes and gigabytes of memory to animate"),
        default=user_preferences.DEFAULT_MAX_AUDIO_MINUTES, min=0.1, max=24 * 60.0, soft_max=240.0, precision=1,
    )

    def draw(self, context):
        layout = self.layout
        box = layout.box()
        box.label(text="Python packages the engine needs")
        draw_dependency_status(box, details=True)
        box.label(text=f"Installed into: {dependencies.user_site_packages()}")
        layout.prop(self, "cpu_threads")
        layout.prop(self, "max_audio_minutes")
        column = layout.column()
        column.prop(self, "wheel_dir")
        column.prop(self, "index_url")
        if not self.wheel_dir and not bpy.app.online_access:
            column.label(text="Online access is off: allow it in System > Network, "
                              "or install from a local wheel folder", icon='INFO')


classes = (THREEDIFACE_AddonPreferences,)
