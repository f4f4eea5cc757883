import stabfit_common


class InputError(stabfit_common.InputError):
    """Bad input to tracking: the message names the file, key or frame and the fix."""
