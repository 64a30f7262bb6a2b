"""`blender --command threediface <command> ...`: the extension's batch entry and its sub-commands.

The id is the extension id because Blender accepts only Python identifiers as command ids
("3diface" is refused). The sub-commands run the Generate and Regenerate Range operators on a
.blend, render a preview, and show or install the dependencies:

    blender --command threediface generate --blend IN.blend --out OUT.blend [--audio FILE]
        [--audio-start FRAME] [--character MESH] [--armature RIG] [--model ID|FOLDER]
        [--takes K] [--seed S] [--guidance S] [--steps N] [--range A B]
        [--transcript TEXT|FILE|auto|recognise] [--recognition-confidence X]
        [--transcript-strength X] [--transcript-span SECONDS]
        [--[no-]transcript-rounding] [--[no-]word-markers]
        [--articulation X] [--head-motion X] [--blink-rate N|model] [--gaze X] [--offset FRAMES]
        [--reference TAKE.{csv,json} [--reference-frames A B] [--reference-strength X]]
        [--emotion NAME] [--emotion-intensity X]
    blender --command threediface regenerate --blend IN.blend --out OUT.blend --range A B
        [--take NAME] [same options as generate]
    blender --command threediface preview --blend IN.blend --out-dir DIR [--character MESH]
        [--frames N] [--size PIXELS] [--columns C] [--video]
    blender --command threediface batch | export | import-take ...   (batch_dialogue.py)

Options left out keep the settings saved in the .blend (Scene > 3DiFACE), so a file set up in
the UI runs the same way here. --audio adds the file as a sound strip at --audio-start (default:
the scene's start frame), as the Audio panel's button does. generate --range makes takes for
frames A..B only; regenerate --range remakes A..B of the active take (or --take).
--transcript pins the lip closures at the times a forced alignment of the text finds (as the
Transcript panel does): the text itself, a text file, or "auto" for the .txt beside the audio.
It is stored in the file's Transcript field; --transcript "" clears it. "recognise" pins the
bilabials speech recognition hears in the audio instead (Source: Recognise from Audio), which
is also what a file with the Automatic source does when it has no text. A transcript that
cannot be read, aligned or recognised is reported as a warning and the takes come from the
audio alone. The dials (the Model section's; ranges and defaults in engine/generation/dials.py)
are stored in the file's settings likewise, and so are --emotion and --emotion-intensity (the
Model section's Emotion and Intensity); Emotion or Intensity keyed in the file's timeline is
read per frame and wins over them. --reference turns on the Model section's Style from
Reference with that take file (rows A..B of it with --reference-frames, else all of it).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys

import bpy

from .app import UserError, check_writable_folder, dependencies, dials, emotion, reference_limits, transcript
from .app.models_folder import CARD_NAME
from .app.scene import settings_of
from .app.takes import activate_take_named, take_record


def _parser(command: str, description: str, *, blend_required: bool = True) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"blender --command threediface {command}", description=description)
    parser.add_argument("--blend", required=blend_required, help="the .blend file to open")
    return parser


def _generation_parser(command: str, description: str, *, one_clip: bool = True) -> argparse.ArgumentParser:
    """generate's and regenerate's options; without one_clip (batch) the audio, its transcript,
    the range and the output come from each line instead."""
    parser = _parser(command, description, blend_required=one_clip)
    parser.set_defaults(out=None, audio=None, audio_start=None, range=None, transcript=None)
    if one_clip:
        parser.add_argument("--out", required=True, help="where to save the result (.blend)")
        parser.add_argument("--audio", help="speech audio file, added as a sound strip")
        parser.add_argument("--audio-start", type=int, help="frame the audio strip starts on (default: scene start)")
    parser.add_argument("--character", help="name of the mesh object to animate")
    parser.add_argument("--armature", help="name of the armature whose neck bone turns the head")
    parser.add_argument("--model", help="'default', an installed model's name, or a model folder")
    parser.add_argument("--takes", type=int, help="number of takes")
    parser.add_argument("--seed", type=int, help="seed of the first take (take k uses seed + k)")
    parser.add_argument("--guidance", "--s", type=float, dest="guidance",
                        help="guidance (the paper's scale s; --s is the older name)")
    parser.add_argument("--steps", type=int, help="denoising steps")
    if one_clip:
        parser.add_argument("--range", type=int, nargs=2, metavar=("A", "B"), help="frame range A..B")
        parser.add_argument("--transcript", metavar="TEXT|FILE|auto|recognise",
                            help="what is said: the text, a text file, 'auto' for the .txt beside the audio, or "
                                 "'recognise' for the words speech recognition hears")
    parser.add_argument("--recognition-confidence", type=float,
                        help="pin a recognised P, B, M from this word confidence up (0..1, default 0)")
    parser.add_argument("--transcript-strength", type=float, help="share of each lip closure pinned (0 < x <= 1)")
    parser.add_argument("--transcript-span", type=float, help="seconds pinned at the middle of each P, B, M, F, V")
    parser.add_argument("--transcript-rounding", action=argparse.BooleanOptionalAction,
                        help="also pin the lip rounding of UW, OW, W")
    parser.add_argument("--word-markers", action=argparse.BooleanOptionalAction,
                        help="timeline markers at the aligned words")
    dials.add_dial_arguments(parser, defaults=False)
    reference_limits.add_reference_arguments(parser, defaults=False)
    emotion.add_emotion_arguments(parser, defaults=False)
    return parser


def _object(name: str, kind: str) -> bpy.types.Object:
    obj = bpy.data.objects.get(name)
    if obj is None or obj.type != kind:
        raise UserError(f"The file has no {kind.lower()} object named '{name}'.")
    return obj


def _apply_settings(args) -> None:
    scene = bpy.context.scene
    settings = settings_of(scene)
    if args.character:
        settings.character = _object(args.character, 'MESH')
        if settings.character.data.shape_keys is None:
            raise UserError(f"'{args.character}' has no shape keys to animate.")
    if args.armature:
        settings.armature = _object(args.armature, 'ARMATURE')
    if args.model:
        is_folder = os.path.isfile(os.path.join(args.model, CARD_NAME))
        settings.model_id = os.path.abspath(args.model) if is_folder else args.model
    for name in ("takes", "seed", "guidance", "steps"):
        value = getattr(args, name)
        if value is not None:
            setattr(settings, name, _in_range(settings, name, value))
    given = {name: getattr(args, name) for name in dials.FLAGS if hasattr(args, name)}  # a dial left out: the file's
    if "blink_rate" in given:
        settings.blink_as_model = given["blink_rate"] is None
    for name, value in given.items():
        if value is not None:
            setattr(settings, name, _in_range(settings, name, value))
    _apply_reference(settings, args)
    if hasattr(args, "emotion"):
        settings.emotion = args.emotion
    if hasattr(args, "emotion_intensity"):
        settings.emotion_intensity = _in_range(settings, "emotion_intensity", args.emotion_intensity)
    if args.audio:
        start = {} if args.audio_start is None else {"frame_start": args.audio_start}
        _call(bpy.ops.threediface.add_sound_strip, filepath=os.path.abspath(args.audio), **start)
    if args.transcript is not None:  # after the audio: "auto" reads the .txt beside it
        note = transcript.apply_transcript_argument(scene, args.transcript)
        if note:
            print(f"warning: {note}", file=sys.stderr)
    if args.recognition_confidence is not None:
        if not 0.0 <= args.recognition_confidence <= 1.0:  # NaN fails too
            raise UserError(f"--recognition-confidence must be between 0 and 1, not {args.recognition_confidence}.")
        settings.recognition_confidence = args.recognition_confidence
    given = {"strength": args.transcript_strength, "span_s": args.transcript_span}
    wanted = dataclasses.replace(transcript.engine_settings(settings),
                                 **{name: value for name, value in given.items() if value is not None})
    wanted.validate()  # out of range: the engine's one sentence, before any work
    settings.transcript_strength, settings.transcript_span = wanted.strength, wanted.span_s
    for name in ("transcript_rounding", "word_markers"):
        if getattr(args, name) is not None:
            setattr(settings, name, getattr(args, name))


def _apply_reference(settings, args) -> None:
    """--reference FILE [--reference-frames A B]: the Model section's Style from Reference with that file."""
    reference, frames = getattr(args, "reference", None), getattr(args, "reference_frames", None)
    reference_limits.check_reference_flags(reference, frames)
    if reference:
        settings.reference_style, settings.reference_source = True, 'FILE'
        settings.reference_file = os.path.abspath(reference)
        settings.reference_whole = frames is None
        if frames is not None:
            settings.reference_first, settings.reference_last = frames
    if hasattr(args, "reference_strength"):
        reference_limits.check_strength(args.reference_strength)
        settings.reference_strength = args.reference_strength


_FLAGS = {"takes": "--takes", "seed": "--seed", "guidance": "--guidance", "steps": "--steps", **dials.FLAGS,
          **emotion.FLAGS}


def _in_range(settings, name: str, value):
    """Blender clamps an out-of-range value silently; a command line says so instead."""
    prop = settings.bl_rna.properties[name]
    if not (prop.hard_min <= value <= prop.hard_max):  # NaN fails too
        raise UserError(f"{_FLAGS[name]} must be between {prop.hard_min} and {prop.hard_max}, not {value}.")
    return value


def _output_path(path: str) -> str:
    """The absolute --out path, refused before any work when it cannot be written."""
    out = os.path.abspath(path)
    if os.path.isdir(out):
        raise UserError(f"--out '{path}' is a folder: name the .blend file to write.")
    check_writable_folder(os.path.dirname(out), "folder of --out")
    return out


def _save(out: str) -> None:
    os.makedirs(os.path.dirname(out), exist_ok=True)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=out)
    except RuntimeError as error:
        raise UserError(f"Saving '{out}' failed ({str(error).removeprefix('Error: ').strip().rstrip('.')}).") from None


def _call(operator, **kwargs) -> None:
    """Run an operator; its ERROR report (Blender raises it as RuntimeError) becomes a UserError."""
    try:
        outcome = operator(**kwargs)
    except RuntimeError as error:
        raise UserError(str(error).removeprefix("Error: ").strip()) from None
    if outcome != {'FINISHED'}:
        raise UserError(f"{operator.idname_py()} did not finish ({', '.join(sorted(outcome))}).")


def _open(path: str) -> None:
    if not os.path.isfile(path):
        raise UserError(f"The file '{path}' does not exist.")
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path))
    except RuntimeError as error:
        detail = str(error).removeprefix("Error: ").strip().rstrip(".")
        raise UserError(f"'{path}' could not be opened as a .blend file ({detail}).") from None


def _run_generation(args, operator) -> int:
    out = _output_path(args.out)
    _open(args.blend)
    _apply_settings(args)
    if getattr(args, "take", None):
        activate_take_named(bpy.context.scene, args.take)
    frame_range = {} if args.range is None else {"range_start": args.range[0], "range_end": args.range[1]}
    before = {action.name for action in bpy.data.actions}
    _call(operator, **frame_range)
    made = sorted(action.name for action in bpy.data.actions if action.name not in before)
    for level, text in transcript.report_lines(take_record(bpy.data.actions[made[0]])):
        print(f"{level.lower()}: {text}", file=sys.stderr if level == 'WARNING' else sys.stdout)
    _save(out)
    print(f"wrote {out}: {', '.join(made)}")
    return 0


def _report_errors(run):
    def wrapped(argv: list[str]) -> int:
        try:
            return run(argv)
        except UserError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
    return wrapped


@_report_errors
def generate_cli(argv: list[str]) -> int:
    args = _generation_parser("generate", "Make new takes from speech audio and save the file.").parse_args(argv)
    return _run_generation(args, bpy.ops.threediface.generate)


@_report_errors
def regenerate_cli(argv: list[str]) -> int:
    parser = _generation_parser("regenerate", "Remake a frame range of a take, keeping the animator's keys.")
    parser.add_argument("--take", help="the take to start from (default: the character's active take)")
    args = parser.parse_args(argv)
    return _run_generation(args, bpy.ops.threediface.regenerate_range)


@_report_errors
def preview_cli(argv: list[str]) -> int:
    from .app.preview import MAX_SIZE, MIN_SIZE, check_preview_size, render_preview

    parser = _parser("preview", "Render a contact sheet (PNG) of the active take, and with --video a video "
                                "with the audio (MP4).")
    parser.add_argument("--out-dir", required=True, help="folder for contact_sheet.png (and preview.mp4)")
    parser.add_argument("--character", help="name of the mesh object to show (default: the file's character)")
    parser.add_argument("--frames", type=int, default=12, help="frames on the contact sheet")
    parser.add_argument("--columns", type=int, default=4, help="contact sheet columns")
    parser.add_argument("--size", type=int, default=320,
                        help=f"frame width and height in pixels ({MIN_SIZE} to {MAX_SIZE}; even with --video)")
    parser.add_argument("--video", action="store_true",
                        help="also render preview.mp4 with the audio, each frame --size pixels "
                             "(every frame renders: slower)")
    args = parser.parse_args(argv)
    check_preview_size(args.size, args.video)  # before the .blend opens: an odd video size fails only at the end
    _open(args.blend)
    if args.character:
        settings_of(bpy.context.scene).character = _object(args.character, 'MESH')
    sheet, video = render_preview(bpy.context.scene, args.out_dir, frames=args.frames, size=args.size,
                                  columns=args.columns, video=args.video)
    print(f"wrote {sheet} and {video}" if video else f"wrote {sheet}")
    return 0


def deps_command(args: list[str]) -> int:
    """`blender --command threediface deps [--install [--wheels DIR] [--index-url URL] [PACKAGE ...]]`.

    Exit status: 0 when every required dependency is present, 2 when some are missing, 1 when
    installing failed or an argument was refused (before pip ran).
    """
    parser = argparse.ArgumentParser(prog="blender --command threediface deps", allow_abbrev=False,
                                     description="Show or install the optional Python packages 3DiFACE needs.")
    parser.add_argument("--install", action="store_true", help="install the pinned packages (or the PACKAGEs named)")
    parser.add_argument("--wheels", default="", metavar="DIR", help="install offline from a folder of wheels "
                        "(anything else in it is skipped, never built)")
    parser.add_argument("--index-url", default="", metavar="URL",
                        help="https package index instead of PyPI (needs Blender's online access)")
    parser.add_argument("packages", nargs="*", help="requirements instead of the pinned set, like soxr==0.5.0.post1")
    # Unknown options come back as entries, refused below like any bad requirement (never given to pip).
    options, unknown = parser.parse_known_args(args)
    try:
        for entry in unknown:
            dependencies.validated_requirement(entry)
        if options.install:
            print(dependencies.install(options.packages or None, wheel_dir=options.wheels, index_url=options.index_url))
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    for status in dependencies.dependency_report():
        where = " (extension folder)" if status.in_extension_folder else ""
        absent = "missing (optional)" if status.dependency.optional else "missing"
        print(f"{status.dependency.import_name:12} {status.version or absent}{where}")
    print(f"site-packages: {dependencies.user_site_packages()}")
    return 2 if dependencies.missing_dependencies() else 0


def _later(name: str):
    """A sub-command of batch_dialogue.py, which imports this module's helpers."""
    def run(argv: list[str]) -> int:
        from . import batch_dialogue
        return getattr(batch_dialogue, name)(argv)
    return run


# name -> (function, one-line help). The function takes the remaining arguments (list[str]) and
# returns an exit status. Add a sub-command with one line here.
SUBCOMMANDS = {
    "deps": (deps_command, "show the optional Python packages; --install installs them"),
    "generate": (generate_cli, "open a .blend, make takes from speech audio, save it"),
    "regenerate": (regenerate_cli, "open a .blend, remake a frame range of a take around the keys, save it"),
    "preview": (preview_cli, "render a contact sheet (PNG) of a take; --video adds a video with the audio (MP4)"),
    "batch": (_later("batch_cli"), "make takes (or .blend, .csv, .json files) for every audio file of a folder"),
    "export": (_later("export_cli"), "write every take to glTF, or one take to Live Link Face CSV or ARKit JSON"),
    "import-take": (_later("import_cli"), "add a Live Link Face CSV or ARKit JSON file as a new take, save"),
}

COMMAND_ID = "threediface"


def usage() -> str:
    width = max(len(name) for name in SUBCOMMANDS)
    lines = [f"usage: blender --command {COMMAND_ID} <command> [options]", "", "commands:"]
    lines += [f"  {name:{width}}  {help_text}" for name, (_, help_text) in SUBCOMMANDS.items()]
    lines += ["", f"Run `blender --command {COMMAND_ID} <command> --help` for a command's options."]
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(usage())
        return 0 if argv else 1
    name, *rest = argv
    if name not in SUBCOMMANDS:
        print(f"error: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 1
    try:
        return SUBCOMMANDS[name][0](rest)
    except SystemExit as exit_request:  # argparse exits on --help and bad options
        return exit_request.code if isinstance(exit_request.code, int) else 1


_handle = None


def register() -> None:
    global _handle
    _handle = bpy.utils.register_cli_command(COMMAND_ID, main)


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
