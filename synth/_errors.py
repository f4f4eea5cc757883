import stabfit_common


class InputError(stabfit_common.InputError):
    """Bad input to synth: the message names the file, key or value and the fix."""
