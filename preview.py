"""A quick look at a take, rendered headless with Workbench: a contact sheet and a video with the audio.

render_preview() renders from a linked copy of the scene (same objects, own render settings and
camera) that it removes afterwards, so the scene itself is left as it was. The frames shown are
the character's active take, else the scene's frame range. The video carries the scene's sound
strips (with a plain audio file as the source, a strip is added to the copy only).
"""
from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import bpy
import numpy as np

from . import workflow
from .bridge import audio_strip
from .engine.core.errors import UserError

CONTACT_SHEET_NAME = "contact_sheet.png"
VIDEO_NAME = "preview.mp4"
_LENS_MM = 50.0
_MARGIN = 1.6  # the moving part of the character (the face) fills 1 / _MARGIN of the frame


def _preview_frames(scene: bpy.types.Scene, mesh: bpy.types.Object) -> tuple[int, int]:
    take = workflow.assigned_take(mesh)
    return workflow.take_span(take) if take is not None else (scene.frame_start, scene.frame_end)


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


def _contact_sheet(scene: bpy.types.Scene, frames: list[int], columns: int, path: Path, work: Path) -> None:
    tiles = []
    _set_output(scene.render.image_settings, 'IMAGE', 'PNG')
    for index, frame in enumerate(frames):
        scene.frame_set(frame)
        scene.render.filepath = str(work / f"frame_{index:03d}.png")
        bpy.ops.render.render(write_still=True, scene=scene.name)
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
    bpy.ops.render.render(animation=True, scene=scene.name)
    os.replace(scene.render.frame_path(frame=first), path)


def render_preview(scene: bpy.types.Scene, out_dir: str | os.PathLike, *, frames: int = 12, size: int = 320,
                   columns: int = 4) -> tuple[Path, Path]:
    """Write out_dir/contact_sheet.png (`frames` frames) and out_dir/preview.mp4 (with audio)."""
    if frames < 1 or columns < 1 or size < 16:
        raise UserError("The preview needs at least 1 frame, 1 column and 16 pixels.")
    mesh = workflow.character_object(scene)
    first, last = _preview_frames(scene, mesh)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    settings = workflow.settings_of(scene)
    file_audio = workflow.audio_placement(scene) if settings.audio_source == 'FILE' and settings.audio_file else None
    copy = scene.copy()  # a linked copy: the same objects and strips, its own settings
    camera = None
    work = Path(tempfile.mkdtemp(prefix="threediface-preview-"))
    try:
        camera = _add_front_camera(copy, mesh)
        _setup_render(copy, size)
        if file_audio is not None:
            audio_strip.add_sound_strip(copy, file_audio.path, round(file_audio.start_frame))
        shown = sorted({int(round(f)) for f in np.linspace(first, last, min(frames, last - first + 1))})
        sheet_path, video_path = out_dir / CONTACT_SHEET_NAME, out_dir / VIDEO_NAME
        # Rendered with the copy as the context's scene: otherwise Blender evaluates no animation
        # for it and every frame shows the same face.
        with bpy.context.temp_override(scene=copy):
            _contact_sheet(copy, shown, min(columns, len(shown)), sheet_path, work)
            _video(copy, first, last, video_path, work)
    finally:
        bpy.data.scenes.remove(copy)
        if camera is not None:
            camera_data = camera.data
            bpy.data.objects.remove(camera)
            bpy.data.cameras.remove(camera_data)
        shutil.rmtree(work, ignore_errors=True)
    return sheet_path, video_path
