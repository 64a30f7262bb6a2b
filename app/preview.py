"""A quick look at a take, rendered headless with Workbench: a contact sheet and a video with the audio.

render_preview() renders from a linked copy of the scene (same objects, own render settings and
camera) that it removes afterwards, so the scene itself is left as it was. The frames shown are
the character's active take, else the scene's frame range. The video carries the scene's sound
strips (with a plain audio file as the source, a strip is added to the copy only).

The output folder is checked and made before anything renders (one sentence when it cannot
be), and both files are rendered into a hidden work folder inside it and moved into place only
when both are done, so a failed render leaves no half-written file (and no folder it made).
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
from .scene import audio_placement, character_object, settings_of
from .takes import assigned_take, take_span

CONTACT_SHEET_NAME = "contact_sheet.png"
VIDEO_NAME = "preview.mp4"
_LENS_MM = 50.0
_MARGIN = 1.6  # the moving part of the character (the face) fills 1 / _MARGIN of the frame


def _preview_frames(scene: bpy.types.Scene, mesh: bpy.types.Object) -> tuple[int, int]:
    take = assigned_take(mesh)
    return take_span(take) if take is not None else (scene.frame_start, scene.frame_end)


def _moving_vertices(mesh: bpy.types.Object) -> np.ndarray:
    """World positions of the vertices that some shape key moves: the face, whatever the body."""
    key = mesh.data.shape_keys
    count = len(mesh.data.vertices)
    rest = np.empty(count * 3, np.float32)
    key.reference_key.data.foreach_get("co", rest)
    moves = np.zeros(count, bool)
    shape = np.empty(count * 3, np.float32)
    for block in key.key_blocks:
        if block != key.reference_key:
            block.data.foreach_get("co", shape)
            distance = np.linalg.norm((shape - rest).reshape(count, 3), axis=1)
            if distance.max() > 0:  # a tenth of the key's largest move: its own region, not the falloff
                moves |= distance > 0.1 * distance.max()
    points = rest.reshape(count, 3)[moves] if moves.any() else rest.reshape(count, 3)
    world = np.array(mesh.matrix_world, np.float64)
    return points @ world[:3, :3].T + world[:3, 3]


def _add_front_camera(scene: bpy.types.Scene, mesh: bpy.types.Object) -> bpy.types.Object:
    """A camera looking along +Y (Blender's front view) at the part of the character that moves."""
    points = _moving_vertices(mesh)
    low, high = points.min(axis=0), points.max(axis=0)
    centre, size = (low + high) / 2, high - low
    camera_data = bpy.data.cameras.new("3DiFACE Preview Camera")
    camera_data.lens = _LENS_MM
    half_fov = camera_data.angle / 2
    distance = _MARGIN * max(size[0], size[2]) / 2 / math.tan(half_fov)
    camera = bpy.data.objects.new("3DiFACE Preview Camera", camera_data)
    scene.collection.objects.link(camera)
    camera.location = (centre[0], low[1] - distance, centre[2])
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
    scene.display.shading.light = 'STUDIO'
    scene.display.shading.color_type = 'MATERIAL'
    scene.view_settings.view_transform = 'Standard'


def _render(scene: bpy.types.Scene, **options) -> None:
    try:
        bpy.ops.render.render(scene=scene.name, **options)
    except RuntimeError as error:  # an encoder or a file Blender cannot write
        detail = str(error).removeprefix("Error: ").strip().split("\n")[0].rstrip(".")
        raise UserError(f"Rendering the preview failed ({detail}).") from None


def _contact_sheet(scene: bpy.types.Scene, frames: list[int], columns: int, path: Path, work: Path) -> None:
    tiles = []
    _set_output(scene.render.image_settings, 'IMAGE', 'PNG')
    for index, frame in enumerate(frames):
        scene.frame_set(frame)
        scene.render.filepath = str(work / f"frame_{index:03d}.png")
        _render(scene, write_still=True)
        image = bpy.data.images.load(scene.render.filepath)
        pixels = np.empty(image.size[0] * image.size[1] * 4, np.float32)
        image.pixels.foreach_get(pixels)
        tiles.append(pixels.reshape(image.size[1], image.size[0], 4))
        bpy.data.images.remove(image)
    height, width = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    sheet = np.ones((rows * height, columns * width, 4), np.float32)
    for index, tile in enumerate(tiles):
        row = rows - 1 - index // columns  # image rows start at the bottom
        column = index % columns
        sheet[row * height:(row + 1) * height, column * width:(column + 1) * width] = tile
    image = bpy.data.images.new("3DiFACE Contact Sheet", columns * width, rows * height, alpha=False)
    try:
        image.pixels.foreach_set(sheet.ravel())
        image.filepath_raw = str(path)
        image.file_format = 'PNG'
        image.save()
    finally:
        bpy.data.images.remove(image)


def _video(scene: bpy.types.Scene, first: int, last: int, path: Path, work: Path) -> None:
    _set_output(scene.render.image_settings, 'VIDEO', 'FFMPEG')
    ffmpeg = scene.render.ffmpeg
    ffmpeg.format, ffmpeg.codec, ffmpeg.audio_codec = 'MPEG4', 'H264', 'AAC'
    ffmpeg.constant_rate_factor = 'MEDIUM'
    scene.frame_start, scene.frame_end = first, last
    scene.render.filepath = str(work / "video")
    _render(scene, animation=True)
    os.replace(scene.render.frame_path(frame=first), path)


def _make_out_dir(out_dir: str | os.PathLike) -> tuple[Path, Path, list[Path]]:
    """The output folder, made now, a hidden work folder in it, and the folders this made (to
    remove them again if the render fails)."""
    folder = check_writable_folder(out_dir, "output folder")
    for name in (CONTACT_SHEET_NAME, VIDEO_NAME):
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


def _publish(work: Path, out_dir: Path) -> tuple[Path, Path]:
    """Move the finished files from the work folder into the output folder (same file system)."""
    targets = out_dir / CONTACT_SHEET_NAME, out_dir / VIDEO_NAME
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
                   columns: int = 4) -> tuple[Path, Path]:
    """Write out_dir/contact_sheet.png (`frames` frames) and out_dir/preview.mp4 (with audio)."""
    if frames < 1 or columns < 1 or size < 16:
        raise UserError("The preview needs at least 1 frame, 1 column and 16 pixels.")
    mesh = character_object(scene)
    if mesh.data.shape_keys is None:
        raise UserError(f"'{mesh.name}' has no shape keys, so there is no face to preview.")
    first, last = _preview_frames(scene, mesh)
    settings = settings_of(scene)
    file_audio = audio_placement(scene) if settings.audio_source == 'FILE' and settings.audio_file else None
    out_dir, work, made = _make_out_dir(out_dir)
    copy = scene.copy()  # a linked copy: the same objects and strips, its own settings
    camera = None
    try:
        camera = _add_front_camera(copy, mesh)
        _setup_render(copy, size)
        if file_audio is not None:
            audio_strip.add_sound_strip(copy, file_audio.path, round(file_audio.start_frame))
        shown = sorted({int(round(f)) for f in np.linspace(first, last, min(frames, last - first + 1))})
        # Rendered with the copy as the context's scene: otherwise Blender evaluates no animation
        # for it and every frame shows the same face.
        with bpy.context.temp_override(scene=copy):
            _contact_sheet(copy, shown, min(columns, len(shown)), work / CONTACT_SHEET_NAME, work)
            _video(copy, first, last, work / VIDEO_NAME, work)
        written = _publish(work, out_dir)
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
    return written
