"""One module per ``cli.py`` sub-command.

Each module provides ``add_arguments(parser)`` (an ``argparse`` sub-parser) and
``run(args) -> int`` (the exit code), and may set ``NEEDS_ADDON = True`` when it uses
Blender operators / scene properties, in which case ``cli.py`` registers the add-on first.
User errors are raised as ``core.errors.MocapInputError`` (exit code 2, no traceback).
"""
