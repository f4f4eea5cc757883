class InputError(ValueError):
    """Bad input to synth: the message names the file, key or value and the fix."""
