"""`blender --command threediface batch|export|import-take`: dialogue in bulk, and takes to and
from files (Live Link Face CSV, ARKit JSON, glTF).

    blender --command threediface batch --dir LINES/ --character MESH [--blend F] [--out-dir D]
        [--format blend|csv|json] [--overwrite] [--armature RIG] [--model M] [--takes K] [--seed S]
        [--guidance S] [--steps N]
    blender --command threediface export --blend F [--take NAME] --out X.csv|X.json|X.glb|X.gltf
    blender --command threediface import-take --blend F --file X.csv|X.json --out OUT.blend
        [--character MESH] [--name TAKE]

batch: every audio file of LINES/ (sorted by name; a .txt beside one is its transcript) is
generated from the scene start. Without --out-dir the takes go into --blend itself (saved in
place; a line whose audio already has a take there is skipped); with --out-dir each line is
made from a fresh copy of --blend and written as <name>.blend, or its first take as <name>.csv /
<name>.json (a line whose output exists is skipped). Without --blend the lines go onto the demo
head in a new file (needs --out-dir). --overwrite remakes lines that are done. A line that fails
is reported in one sentence and the next one goes on; the exit status is 1 when any failed.
"""
from __future__ import annotations

import os
import sys

import bpy

from .app import UserError
from .app.dialogue import dialogue_lines, has_take_for, run_lines, solo_sound_strip
from .app.scene import character_object, settings_of
from .app.take_files import GLTF_FORMATS, export_take_file, export_takes_gltf, import_take_file
from .app.takes import assigned_take, find_take
from .batch_command import _apply_settings, _call, _generation_parser, _object, _open, _output_path, _parser
from .batch_command import _report_errors, _save

_DEMO_HEAD = "3DiFACE_DemoHead"


def _batch_parser():
    parser = _generation_parser("batch", "Make takes for every audio file of a folder.", one_clip=False)
    parser.add_argument("--dir", required=True, help="the folder of audio files")
    parser.add_argument("--out-dir", help="one output per line here (default: the takes go into --blend)")
    parser.add_argument("--format", choices=("blend", "csv", "json"), default="blend", help="output of each line")
    parser.add_argument("--overwrite", action="store_true", help="remake lines that are done")
    return parser


def _start(args) -> None:
    if args.blend:
        _open(args.blend)
        return
    bpy.ops.wm.read_homefile(use_empty=True)
    _call(bpy.ops.threediface.add_demo_head)
    args.character = args.character or _DEMO_HEAD


def _transcript_text(line) -> str:
    if line.transcript is None:
        return ""
    try:
        return line.transcript.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise UserError(f"The transcript '{line.transcript}' could not be read ({error.strerror or error}).") from None


_LINE_SETTINGS = ("audio_file", "audio_source", "sound_strip", "transcript")


def _make_line(line) -> list[str]:
    """Generate one line into the open scene; returns the take names. A line that fails leaves
    the scene as it was (its sound strip removed, the audio and transcript settings put back)."""
    scene = bpy.context.scene
    settings = settings_of(scene)
    kept = {name: getattr(settings, name) for name in _LINE_SETTINGS}
    strips_before = set(scene.sequence_editor.strips_all.keys()) if scene.sequence_editor else set()
    before = {action.name for action in bpy.data.actions}
    try:
        _call(bpy.ops.threediface.add_sound_strip, filepath=str(line.audio), frame_start=scene.frame_start)
        settings.transcript = _transcript_text(line)
        _call(bpy.ops.threediface.generate)
    except UserError:
        editor = scene.sequence_editor
        for name in (set(editor.strips_all.keys()) - strips_before) if editor else ():
            editor.strips.remove(editor.strips_all[name])
        for name, value in kept.items():
            setattr(settings, name, value)
        raise
    solo_sound_strip(scene, settings.sound_strip)
    return sorted(action.name for action in bpy.data.actions if action.name not in before)


def _into_file(args, line) -> str:
    _start(args)
    _apply_settings(args)
    made = _make_line(line)
    if args.format == "blend":
        _save(str(line.out))
    else:
        take = assigned_take(character_object(bpy.context.scene, None))
        export_take_file(bpy.context.scene, take, line.out)
    return f"{', '.join(made)} -> {line.out}"


@_report_errors
def batch_cli(argv: list[str]) -> int:
    args = _batch_parser().parse_args(argv)
    if args.format != "blend" and not args.out_dir:
        raise UserError(f"--format {args.format} writes one file per line: give --out-dir.")
    if not args.blend and not args.out_dir:
        raise UserError("Without --blend the takes have no file to go into: give --blend or --out-dir.")
    lines = dialogue_lines(args.dir, args.out_dir, "." + args.format if args.out_dir else None)
    echo = lambda text: print(text, flush=True)  # noqa: E731
    warn = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    if args.out_dir:
        outcome = run_lines(lines, lambda line: _into_file(args, line), overwrite=args.overwrite, echo=echo, warn=warn)
        return outcome.exit_status
    out = os.path.abspath(args.blend)
    _start(args)
    _apply_settings(args)
    outcome = run_lines(lines, lambda line: ", ".join(_make_line(line)), overwrite=args.overwrite,
                        done=has_take_for, echo=echo, warn=warn)
    if outcome.made:
        _save(out)
        echo(f"wrote {out}")
    return outcome.exit_status


@_report_errors
def export_cli(argv: list[str]) -> int:
    parser = _parser("export", "Write takes to a file: every take to glTF, or one take to CSV or JSON.")
    parser.add_argument("--out", required=True, help="X.csv (Live Link Face), X.json (ARKit), X.glb or X.gltf")
    parser.add_argument("--take", help="the take for .csv / .json (default: the character's active take)")
    args = parser.parse_args(argv)
    out = _output_path(args.out)
    _open(args.blend)
    if os.path.splitext(out)[1].lower() in GLTF_FORMATS:
        names = export_takes_gltf(out)
        print(f"wrote {out}: {len(names)} animations ({', '.join(names)})")
        return 0
    take = find_take(args.take) if args.take else assigned_take(character_object(bpy.context.scene, None))
    if take is None:
        raise UserError("The character has no active take: name one with --take.")
    print(f"wrote {export_take_file(bpy.context.scene, take, out)}: {take.name}")
    return 0


@_report_errors
def import_cli(argv: list[str]) -> int:
    parser = _parser("import-take", "Add a Live Link Face CSV or ARKit JSON file as a new take and save.")
    parser.add_argument("--file", required=True, help="the .csv or .json to import")
    parser.add_argument("--out", required=True, help="where to save the result (.blend)")
    parser.add_argument("--character", help="name of the mesh object to animate")
    parser.add_argument("--name", default="", help="name of the new take")
    args = parser.parse_args(argv)
    out = _output_path(args.out)
    _open(args.blend)
    if args.character:
        settings_of(bpy.context.scene).character = _object(args.character, 'MESH')
    take, missing = import_take_file(bpy.context.scene, args.file, args.name)
    _save(out)
    print(f"wrote {out}: {take.name}" + (f" ({len(missing)} ARKit shapes absent)" if missing else ""))
    return 0
