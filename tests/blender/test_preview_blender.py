"""`blender --command threediface preview` frames any character, and the contact sheet alone is quick
(installed extension, Blender 5.0 and 4.5).

The demo head with a take, its rig scaled to 0.01, 1 and 100: every contact sheet shows the face
(its pixels differ from the background, and its tiles from each other) and frames it alike; the
MP4 is made only when asked for, at the sheet's frame size. The time is guarded loosely (the
measurement is tools/preview_benchmark.py).
"""
import pytest

from snippets import DEMO_CLIP, SCENE_PRELUDE, run_snippet, save_tiny_model

pytestmark = pytest.mark.blender

SIZE = 64

_PREVIEW = SCENE_PRELUDE + r"""
import contextlib, io, time
def run(argv):
    text = io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
        status = addon.batch_command.main(argv)
    return [status, text.getvalue(), time.perf_counter() - started]

def sheet_pixels(path):
    image = bpy.data.images.load(path)
    pixels = np.empty(image.size[0] * image.size[1] * 4, np.float32)
    image.pixels.foreach_get(pixels)
    size = list(image.size)
    bpy.data.images.remove(image)
    return size, pixels.reshape(size[1], size[0], 4)[..., :3]

scene = fresh_scene(fps=24)
head, rig = add_head()
scene.threediface.character = head
call(bpy.ops.threediface.add_sound_strip, filepath=CLIP)
assert call(bpy.ops.threediface.generate)[0] == ["FINISHED"]
out = {}
for scale in (0.01, 1.0, 100.0):
    rig.scale = (scale, scale, scale)
    bpy.ops.wm.save_as_mainfile(filepath=f"{FOLDER}/scale.blend")
    folder = f"{FOLDER}/sheet-{scale}"
    status = run(["preview", "--blend", f"{FOLDER}/scale.blend", "--out-dir", folder, "--frames", "6",
                  "--columns", "3", "--size", str(SIZE)])
    size, pixels = sheet_pixels(f"{folder}/contact_sheet.png")
    background = pixels[0, 0]
    face = np.abs(pixels - background).max(axis=2) > 0.05
    tiles = pixels.reshape(2, SIZE, 3, SIZE, 3).transpose(0, 2, 1, 3, 4).reshape(6, -1)
    out[str(scale)] = {"status": status[:2], "seconds": status[2], "size": size, "face_share": float(face.mean()),
                       "face_rows": np.flatnonzero(face.any(axis=1)).tolist()[::max(1, face.shape[0] // 8)],
                       "tile_change": float(np.abs(tiles[1:] - tiles[0]).mean(axis=1).max()),
                       "files": sorted(os.listdir(folder))}
    bpy.ops.wm.open_mainfile(filepath=f"{FOLDER}/scale.blend")
    scene, head, rig = bpy.context.scene, bpy.data.objects["3DiFACE_DemoHead"], bpy.data.objects["3DiFACE_DemoHead_Rig"]
out["video"] = run(["preview", "--blend", f"{FOLDER}/scale.blend", "--out-dir", f"{FOLDER}/video", "--frames", "2",
                    "--size", str(SIZE), "--video"])[:2]
clip = bpy.data.movieclips.load(f"{FOLDER}/video/preview.mp4")
out["video_clip"] = [list(clip.size), clip.frame_duration, sorted(os.listdir(f"{FOLDER}/video"))]
out["left_behind"] = [[s.name for s in bpy.data.scenes], len(bpy.data.cameras), len(bpy.data.meshes)]
bpy.ops.wm.open_mainfile(filepath=f"{FOLDER}/scale.blend")
out["meshes_in_file"] = len(bpy.data.meshes)
# A .blend that does not exist: a size refused before it is opened gets its own message.
for size, video in (("65", True), ("15", False), ("4097", False), ("65", False)):
    folder = f"{FOLDER}/size-{size}-{video}"
    status = run(["preview", "--blend", f"{FOLDER}/missing.blend", "--out-dir", folder, "--size", size]
                 + ["--video"] * video)
    out[f"size {size} {video}"] = status[:2] + [os.path.exists(folder)]
emit(out)
"""


@pytest.fixture(scope="module")
def previews(tmp_path_factory):
    pytest.importorskip("torch")
    model = save_tiny_model(tmp_path_factory.mktemp("tiny-model") / "tiny")
    return run_snippet(_PREVIEW, "", model, timeout=600, CLIP=str(DEMO_CLIP),
                       FOLDER=str(tmp_path_factory.mktemp("preview")), SIZE=SIZE).result


@pytest.mark.parametrize("scale", ["0.01", "1.0", "100.0"])
def test_a_tiny_a_normal_and_a_huge_character_all_show_on_the_contact_sheet(previews, scale):
    sheet = previews[scale]
    assert sheet["status"][0] == 0 and "contact_sheet.png" in sheet["status"][1], sheet["status"]
    assert sheet["size"] == [3 * SIZE, 2 * SIZE]
    assert 0.15 < sheet["face_share"] < 0.9, "the face does not fill its tiles"
    assert sheet["tile_change"] > 1e-3, "every tile shows the same frame"
    assert sheet["files"] == ["contact_sheet.png"], "without --video only the sheet is written"
    assert sheet["face_share"] == pytest.approx(previews["1.0"]["face_share"], abs=0.02), "framed unlike scale 1"


def test_the_contact_sheet_alone_takes_seconds(previews):
    # Loose: the benchmark measures 12 frames at 320 pixels; here 6 small frames on a shared machine.
    assert max(previews[scale]["seconds"] for scale in ("0.01", "1.0", "100.0")) < 15


@pytest.mark.parametrize("size,video,message", [
    ("65", True, "The preview size must be an even number of pixels from 16 to 4096 for a video, not 65."),
    ("15", False, "The preview size must be a number of pixels from 16 to 4096, not 15."),
    ("4097", False, "The preview size must be a number of pixels from 16 to 4096, not 4097."),
    ("65", False, "does not exist"),  # an odd size is fine for the sheet alone: the next check speaks
])
def test_a_size_the_render_cannot_use_is_refused_before_the_file_opens(previews, size, video, message):
    status, text, folder_made = previews[f"size {size} {video}"]
    assert status == 1 and message in text and text.count("error:") == 1, text
    assert not folder_made


def test_video_is_made_on_request_at_the_sheets_frame_size_and_nothing_is_left_behind(previews):
    status, text = previews["video"]
    assert status == 0 and "preview.mp4" in text, text
    size, frames, files = previews["video_clip"]
    assert size == [SIZE, SIZE] and frames > 2 and files == ["contact_sheet.png", "preview.mp4"]
    left_scenes, cameras, meshes = previews["left_behind"]
    assert left_scenes == ["Scene"] and cameras == 0 and meshes == previews["meshes_in_file"]
