"""Render the procedural demo head headless with Workbench, for looking at it.

    .venv/bin/python tools/render_demo_head.py [--out out/renders] [--views front,three_quarter,keys,neck]

Writes front.png and three_quarter.png (whole head), key_<name>.png for the rest pose and
each shape key at weight 1 (face close-up), shape_keys_sheet.png (all of those in one
labelled contact sheet) and neck_turned.png (neck bone yawed and nodded).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import bpy
import numpy as np
from mathutils import Euler, Quaternion, Vector

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import in_process  # noqa: E402,F401  (the repository root as the package `threediface`)
from threediface.bridge.demo_head import build_demo_head  # noqa: E402

FACE_TARGET = Vector((0.0, -0.05, 0.176))
HEAD_TARGET = Vector((0.0, 0.0, 0.19))
SHEET_COLUMNS = 5
KEY_TILE = 400  # pixels per shape-key render


def setup_scene(size: int):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.film_transparent = False
    shading = scene.display.shading
    shading.light = "STUDIO"
    shading.studio_light = "paint.sl" if "paint.sl" in _studio_lights() else shading.studio_light
    shading.color_type = "VERTEX"
    shading.show_cavity = True
    shading.cavity_type = "BOTH"
    shading.cavity_ridge_factor = 0.6
    shading.cavity_valley_factor = 1.0
    shading.curvature_ridge_factor = 0.5
    shading.curvature_valley_factor = 0.7
    shading.show_specular_highlight = True
    scene.display.render_aa = "16"
    world = bpy.data.worlds.new("Studio")
    world.color = (0.30, 0.32, 0.35)
    scene.world = world
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene, cam


def _studio_lights():
    return {light.name for light in bpy.context.preferences.studio_lights}


def aim(cam, target: Vector, yaw_deg: float, pitch_deg: float, distance: float, lens: float):
    """Place the camera on a sphere around target: yaw 0 looks at the face (from -y)."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    offset = Vector((math.sin(yaw) * math.cos(pitch), -math.cos(yaw) * math.cos(pitch), math.sin(pitch)))
    cam.location = target + distance * offset
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.lens = lens
    cam.data.clip_start = 0.01


def render(scene, path: Path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    return path


def label(scene, cam, text: str):
    """A caption in the camera's lower-left corner, nearer than the head so nothing hides it
    (reused between renders)."""
    obj = bpy.data.objects.get("Caption")
    if obj is None:
        curve = bpy.data.curves.new("Caption", "FONT")
        curve.size = 0.005
        obj = bpy.data.objects.new("Caption", curve)
        scene.collection.objects.link(obj)
        obj.parent = cam
        obj.location = (-0.0405, -0.0405, -0.2)
        obj.color = (0.0, 0.0, 0.0, 1.0)
    obj.data.body = text
    obj.hide_render = not text


def contact_sheet(paths: list[Path], out: Path, columns: int):
    images = [bpy.data.images.load(str(p)) for p in paths]
    w, h = images[0].size
    rows = math.ceil(len(images) / columns)
    sheet = np.ones((rows * h, columns * w, 4), dtype=np.float32)
    for k, img in enumerate(images):
        px = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        r, c = divmod(k, columns)
        # Blender images start at the bottom row; the sheet's first tile goes top-left.
        y0 = (rows - 1 - r) * h
        sheet[y0:y0 + h, c * w:(c + 1) * w] = px.reshape(h, w, 4)
    result = bpy.data.images.new("sheet", columns * w, rows * h, alpha=True)
    result.pixels.foreach_set(sheet.ravel())
    result.filepath_raw = str(out)
    result.file_format = "PNG"
    result.save()
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/renders")
    parser.add_argument("--views", default="front,three_quarter,keys,neck")
    parser.add_argument("--size", type=int, default=640)
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    views = set(args.views.split(","))

    scene, cam = setup_scene(args.size)
    head, rig = build_demo_head(bpy.context)
    keys = head.data.shape_keys.key_blocks
    written = []
    if "front" in views:
        aim(cam, HEAD_TARGET, 0, 4, 1.0, 85)
        written.append(render(scene, out / "front.png"))
    if "three_quarter" in views:
        aim(cam, HEAD_TARGET, 38, 8, 1.0, 85)
        written.append(render(scene, out / "three_quarter.png"))
    if "face" in views:
        aim(cam, FACE_TARGET, 0, 2, 0.5, 85)
        written.append(render(scene, out / "face.png"))
    if "side" in views:
        aim(cam, HEAD_TARGET, 90, 0, 1.0, 85)
        written.append(render(scene, out / "side.png"))
    if "keys" in views:
        scene.render.resolution_x = scene.render.resolution_y = KEY_TILE
        aim(cam, FACE_TARGET, 22, 4, 0.40, 85)
        tiles = []
        for name in ["rest"] + [kb.name for kb in keys[1:]]:
            for kb in keys[1:]:
                kb.value = 1.0 if kb.name == name else 0.0
            label(scene, cam, name)
            tiles.append(render(scene, out / f"key_{name}.png"))
        for kb in keys[1:]:
            kb.value = 0.0
        label(scene, cam, "")
        written += tiles
        written.append(contact_sheet(tiles, out / "shape_keys_sheet.png", SHEET_COLUMNS))
        scene.render.resolution_x = scene.render.resolution_y = args.size
    if "neck" in views:
        neck = rig.pose.bones["neck"]
        neck.rotation_quaternion = Euler((math.radians(-12), math.radians(30), 0.0), "XYZ").to_quaternion()
        aim(cam, HEAD_TARGET, 0, 4, 1.0, 85)
        written.append(render(scene, out / "neck_turned.png"))
        neck.rotation_quaternion = Quaternion()
    for path in written:
        print(path)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
