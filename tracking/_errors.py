class InputError(ValueError):
    """Bad input to tracking: the message names the file, key or frame and the fix."""
