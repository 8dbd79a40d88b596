"""Exceptions raised for bad user input.  Messages always name the file, camera or frame."""


class MocapInputError(ValueError):
    """Bad input from the user: a file that is missing or does not parse, a camera
    without footage, mismatched frame counts, ...  ``str(err)`` is shown to the user
    as is, so it must name the offending file / camera / frame."""


class CalibrationError(MocapInputError):
    """A calibration file is missing, unreadable or inconsistent."""


class FootageError(MocapInputError):
    """A video / image sequence is missing, unreadable or inconsistent with the rig."""
