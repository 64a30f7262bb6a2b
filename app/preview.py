"""A quick look at a take, rendered headless with Workbench: a contact sheet, and a video with the
audio when asked for (the sheet is one render, app/preview_sheet.py; the video renders every frame).

render_preview() renders from a linked copy of the scene (same objects, own render settings and
camera) that it removes afterwards, so the scene itself is left as it was. The frames shown are
the character's active take, else the scene's frame range. The video carries the scene's sound
strips (with a plain audio file as the source, a strip is added to the copy only).

The output folder is checked and made before anything renders (one sentence when it cannot
be), and the files are rendered into a hidden work folder inside it and moved into place only
when all are done, so a failed render leaves no half-written file (and no folder it made).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import bpy
import numpy as np

from ..bridge import audio_strip
from ..engine.core.errors import UserError
from ..engine.core.safe_paths import check_writable_folder
from .preview_sheet import FaceBox, build_sheet, clip_range, face_box
from .scene import audio_placement, character_object, settings_of
from .takes import assigned_take, take_span

CONTACT_SHEET_NAME = "contact_sheet.png"
VIDEO_NAME = "preview.mp4"
_LENS_MM = 50.0
MIN_SIZE, MAX_SIZE = 16, 4096  # pixels of one frame: a readable face, a render that fits in memory


def check_preview_size(size: int, video: bool) -> int:
    """`size` unless a preview cannot render at it; callers check before any work is done."""
    # H.264 stores colour at half resolution (4:2:0), so the encoder refuses an odd width or height.
    if not MIN_SIZE <= size <= MAX_SIZE or (video and size % 2):
        kind = "an even number of pixels" if video else "a number of pixels"
        raise UserError(f"The preview size must be {kind} from {MIN_SIZE} to {MAX_SIZE}"
                        f"{' for a video' if video else ''}, not {size}.")
    return size


def _preview_frames(scene: bpy.types.Scene, mesh: bpy.types.Object) -> tuple[int, int]:
    take = assigned_take(mesh)
    return take_span(take) if take is not None else (scene.frame_start, scene.frame_end)


def _add_front_camera(scene: bpy.types.Scene, box: FaceBox) -> bpy.types.Object:
    """A camera looking along +Y (Blender's front view) at the face, clipped for its size."""
    camera_data = bpy.data.cameras.new("3DiFACE Preview Camera")
    camera_data.lens = _LENS_MM
    distance = box.tile / 2 / math.tan(camera_data.angle / 2)
    clip_range(camera_data, distance, box)
    camera = bpy.data.objects.new("3DiFACE Preview Camera", camera_data)
    scene.collection.objects.link(camera)
    centre = box.centre
    camera.location = (centre[0], box.low[1] - distance, centre[2])
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = camera
    return camera


def _set_output(image_settings, media_type: str, file_format: str) -> None:
    # Blender 5.0 groups formats by media type (image / video); 4.5 has no such property.
    if "media_type" in image_settings.bl_rna.properties.keys():
        image_settings.media_type = media_type
    image_settings.file_format = file_format


def _setup_render(scene: bpy.types.Scene, size: int) -> None:
    render = scene.render
    render.engine = 'BLENDER_WORKBENCH'
    render.resolution_x = render.resolution_y = size
    render.resolution_percentage = 100
    render.film_transparent = False
    # One sample and FXAA: Workbench's default 8 samples cost 8 times the rendering on a CPU
    # (software OpenGL), for edges a preview does not need.
    scene.display.render_aa = 'FXAA'
    scene.display.shading.light = 'STUDIO'
    scene.display.shading.color_type = 'MATERIAL'
    scene.view_settings.view_transform = 'Standard'


def _render(scene: bpy.types.Scene, **options) -> None:
    try:
        bpy.ops.render.render(scene=scene.name, **options)
    except RuntimeError as error:  # an encoder or a file Blender cannot write
        detail = str(error).removeprefix("Error: ").strip().split("\n")[0].rstrip(".")
        raise UserError(f"Rendering the preview failed ({detail}).") from None


def _contact_sheet(scene: bpy.types.Scene, mesh: bpy.types.Object, frames: list[int], columns: int,
                   box: FaceBox, size: int, path: Path) -> None:
    """One render of every shown frame side by side (app/preview_sheet.py)."""
    sheet = build_sheet(scene, mesh, frames, columns, box)
    try:
        _setup_render(sheet.scene, size)
        rows = math.ceil(len(frames) / columns)
        sheet.scene.render.resolution_x, sheet.scene.render.resolution_y = columns * size, rows * size
        _set_output(sheet.scene.render.image_settings, 'IMAGE', 'PNG')
        sheet.scene.render.image_settings.color_mode = 'RGB'
        sheet.scene.render.filepath = str(path)
        with bpy.context.temp_override(scene=sheet.scene):
            _render(sheet.scene, write_still=True)
    finally:
        sheet.remove()


def _video(scene: bpy.types.Scene, first: int, last: int, path: Path, work: Path) -> None:
    _set_output(scene.render.image_settings, 'VIDEO', 'FFMPEG')
    ffmpeg = scene.render.ffmpeg
    ffmpeg.format, ffmpeg.codec, ffmpeg.audio_codec = 'MPEG4', 'H264', 'AAC'
    ffmpeg.constant_rate_factor = 'MEDIUM'
    scene.frame_start, scene.frame_end = first, last
    scene.render.filepath = str(work / "video")
    _render(scene, animation=True)
    os.replace(scene.render.frame_path(frame=first), path)


def _make_out_dir(out_dir: str | os.PathLike, names: tuple[str, ...]) -> tuple[Path, Path, list[Path]]:
    """The output folder, made now, a hidden work folder in it, and the folders this made (to
    remove them again if the render fails)."""
    folder = check_writable_folder(out_dir, "output folder")
    for name in names:
        target = folder / name
        if os.path.lexists(target) and not target.is_file():  # a folder, a FIFO, a link to nothing
            raise UserError(f"'{target}' is in the way of the preview: it is not a file that can be replaced.")
    made = [part for part in (folder, *folder.parents) if not os.path.lexists(part)]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=".threediface-preview-", dir=folder))
    except OSError as error:
        _remove_folders(made)
        raise UserError(f"The output folder '{folder}' could not be made ({error.strerror or error}).") from None
    return folder, work, made


def _remove_folders(made: list[Path]) -> None:
    for folder in made:  # deepest first; a folder something else wrote into stays
        try:
            folder.rmdir()
        except OSError:
            pass


def _publish(work: Path, out_dir: Path, names: tuple[str, ...]) -> tuple[Path, ...]:
    """Move the finished files from the work folder into the output folder (same file system)."""
    targets = tuple(out_dir / name for name in names)
    moved = []
    try:
        for target in targets:
            os.replace(work / target.name, target)
            moved.append(target)
    except OSError as error:
        for target in moved:  # no new contact sheet without its video
            target.unlink(missing_ok=True)
        raise UserError(f"The preview could not be written to '{out_dir}' ({error.strerror or error}).") from None
    return targets


def render_preview(scene: bpy.types.Scene, out_dir: str | os.PathLike, *, frames: int = 12, size: int = 320,
                   columns: int = 4, video: bool = False) -> tuple[Path, Path | None]:
    """Write out_dir/contact_sheet.png (`frames` frames, each `size` pixels square) and, with
    `video`, out_dir/preview.mp4 (with audio, `size` pixels square); returns their paths (None:
    no video asked for)."""
    if frames < 1 or columns < 1:
        raise UserError("The preview needs at least 1 frame and 1 column.")
    check_preview_size(size, video)
    mesh = character_object(scene)
    if mesh.data.shape_keys is None:
        raise UserError(f"'{mesh.name}' has no shape keys, so there is no face to preview.")
    first, last = _preview_frames(scene, mesh)
    settings = settings_of(scene)
    file_audio = audio_placement(scene) if video and settings.audio_source == 'FILE' and settings.audio_file else None
    names = (CONTACT_SHEET_NAME, VIDEO_NAME) if video else (CONTACT_SHEET_NAME,)
    out_dir, work, made = _make_out_dir(out_dir, names)
    copy = scene.copy()  # a linked copy: the same objects and strips, its own settings
    camera = None
    try:
        shown = sorted({int(round(f)) for f in np.linspace(first, last, min(frames, last - first + 1))})
        # Evaluated with the copy as the context's scene: otherwise Blender evaluates no animation
        # for it and every frame shows the same face.
        with bpy.context.temp_override(scene=copy):
            box = face_box(copy, mesh, shown)
            _contact_sheet(copy, mesh, shown, min(columns, len(shown)), box, size, work / CONTACT_SHEET_NAME)
            if video:
                camera = _add_front_camera(copy, box)
                _setup_render(copy, size)
                if file_audio is not None:
                    audio_strip.add_sound_strip(copy, file_audio.path, round(file_audio.start_frame))
                _video(copy, first, last, work / VIDEO_NAME, work)
        written = _publish(work, out_dir, names)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)  # before its folder can go
        _remove_folders(made)
        raise
    finally:
        bpy.data.scenes.remove(copy)
        if camera is not None:
            camera_data = camera.data
            bpy.data.objects.remove(camera)
            bpy.data.cameras.remove(camera_data)
        shutil.rmtree(work, ignore_errors=True)
    return written[0], written[1] if video else None
