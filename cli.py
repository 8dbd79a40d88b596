#!/usr/bin/env python3
"""Headless entry point of Markerless Mocap.

Both forms behave the same::

    python cli.py <command> [args]                                   # bpy as a Python module
    blender -b --python-exit-code 1 -P cli.py -- <command> [args]    # inside Blender

Inside Blender the command line is what follows ``--``.  Each command is a module
``markerless_mocap.headless.<command>`` with ``add_arguments(parser)`` and
``run(args) -> int``; a module that declares ``NEEDS_ADDON = True`` gets the add-on
registered (operators, ``scene.mocap``) before it runs.  Commands of ``COMMANDS`` whose
module does not exist (yet) are left out of the table.

Exit codes: the command's return value; 2 for a user error (``MocapInputError``: the
message is printed as ``error: <message>`` without a traceback) or a usage error; 1 for an
unexpected error (traceback printed).
"""
import argparse
import importlib
import importlib.util
import os
import sys
import traceback

ROOT = os.path.dirname(os.path.abspath(__file__))
PACKAGE = "markerless_mocap"

# Order of the sub-commands in --help.  Adding a command = adding headless/<name>.py.
COMMANDS = ("rig", "studio", "track", "batch", "export", "clean", "retarget", "demo")


def in_blender():
    """True when running inside the Blender executable (not bpy as a Python module)."""
    bpy = sys.modules.get("bpy")
    return bool(bpy is not None and getattr(bpy.app, "binary_path", ""))


def command_argv(argv=None, blender=None):
    """The command's own arguments from a full ``sys.argv``-like list.

    In the Blender form (``blender [options] -P cli.py -- <command> ...``) these are the items
    after the first ``--`` (none when there is no ``--``); in the Python form
    (``python cli.py <command> ...``) everything after the script name.  ``blender`` forces
    the form (None: detect from the running executable or ``argv[0]``).
    """
    argv = list(sys.argv if argv is None else argv)
    if blender is None:
        exe = os.path.basename(argv[0]).lower() if argv else ""
        blender = in_blender() or exe.startswith("blender")
    if blender:
        return argv[argv.index("--") + 1:] if "--" in argv else []
    return argv[1:]


def install_package():
    """Make the repository importable as ``markerless_mocap`` (core only, no registration)."""
    if ROOT not in sys.path:
        sys.path.insert(0, ROOT)
    import _pkgalias
    return _pkgalias.install(PACKAGE)


def ensure_addon():
    """Register the add-on (operators, panels, ``scene.mocap``) unless it already is.

    Returns the add-on module when this call registered it (the caller unregisters it when
    done), None when it was already registered (e.g. the installed extension inside Blender).
    """
    import bpy
    if hasattr(bpy.types, "MOCAP_OT_import_rig") and hasattr(bpy.types.Scene, "mocap"):
        return None
    import _pkgalias
    addon = _pkgalias.load_addon(PACKAGE)
    addon.register()
    return addon


def available_commands(names=COMMANDS):
    """``{name: module}`` for the commands whose ``headless/<name>.py`` exists, in order."""
    table = {}
    for name in names:
        full = "{}.headless.{}".format(PACKAGE, name)
        if importlib.util.find_spec(full) is None:
            continue
        table[name] = importlib.import_module(full)
    return table


def build_parser(commands):
    parser = argparse.ArgumentParser(
        prog="cli.py",
        description="Markerless Mocap, headless.  Inside Blender: "
                    "blender -b --python-exit-code 1 -P cli.py -- <command> [args]")
    sub = parser.add_subparsers(dest="command", metavar="<command>")
    for name, mod in commands.items():
        doc = (mod.__doc__ or "").strip().splitlines()
        summary = getattr(mod, "HELP", doc[0] if doc else name)
        p = sub.add_parser(name, help=summary, description=(mod.__doc__ or summary),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        mod.add_arguments(p)
    return parser


def main(argv=None):
    """Run one command; returns the process exit code (see module docstring)."""
    args_list = command_argv(argv)
    install_package()
    errors = importlib.import_module(PACKAGE + ".core.errors")
    try:
        commands = available_commands()
        parser = build_parser(commands)
    except Exception:
        traceback.print_exc()
        return 1
    try:
        args = parser.parse_args(args_list)
    except SystemExit as ex:  # --help (0) or a usage error (2)
        return int(ex.code or 0)
    if not args.command:
        parser.print_help(sys.stderr)
        return 2
    mod = commands[args.command]
    addon = None
    try:
        if getattr(mod, "NEEDS_ADDON", False):
            addon = ensure_addon()
        code = mod.run(args)
        return int(code or 0)
    except errors.MocapInputError as ex:
        print("error: {}".format(ex), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        return 1
    finally:
        if addon is not None:
            # bpy as a module deadlocks at process exit while add-on classes are still
            # registered (bpy 4.5.4): always unregister what we registered.
            try:
                addon.unregister()
            except Exception:
                traceback.print_exc()


def exit_process(code):
    """Exit with ``code``.  With bpy imported as a Python module, a static destructor of
    ``bpy/__init__.so`` (a thread-pool ``GlobalState``) deadlocks at process exit when
    classes are left registered (bpy 4.5.4: the process sleeps forever in
    ``pthread_cond_destroy``).  ``main`` unregisters what it registered; as a safety net
    (a command that registers classes itself) the module form ends with ``os._exit`` after
    flushing: every output is already written (atomically) by then.  Inside Blender:
    ``sys.exit``."""
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules and not in_blender():
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    exit_process(main())
