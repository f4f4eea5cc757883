class InputError(ValueError):
    """Bad input to fitting: the message names the file, row or key and what would fix it."""
