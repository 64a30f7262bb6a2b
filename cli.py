"""`blender --command threediface <command> ...`: the extension's batch entry.

The id is the extension id because Blender accepts only Python identifiers as command ids
("3diface" is refused).

Each sub-command lives in a module of this package and is imported only when it runs, so
registering the batch command at start-up costs nothing (and imports no torch).
"""
import importlib
import sys

import bpy

COMMAND_ID = "threediface"

# name -> ("module:function" inside this package, one-line help). The function takes the remaining
# arguments (list[str]) and returns an exit status. Add a sub-command with one line here.
SUBCOMMANDS = {
    "deps": ("dependencies:run_cli", "show the optional Python packages; --install installs them"),
    "generate": ("batch:generate_cli", "open a .blend, make takes from speech audio, save it"),
    "regenerate": ("batch:regenerate_cli", "open a .blend, remake a frame range of a take around the keys, save it"),
    "preview": ("batch:preview_cli", "render a contact sheet (PNG) and a video with the audio (MP4) of a take"),
}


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
    module_name, function_name = SUBCOMMANDS[name][0].split(":")
    module = importlib.import_module(f".{module_name}", __package__)
    try:
        return getattr(module, function_name)(rest)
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
