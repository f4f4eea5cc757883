class InputError(ValueError):
    """Bad input: the message names the file, row or key and what would fix it.

    Each package raises its own subclass (``fitting.InputError``, ``tracking.InputError``,
    ``synth.InputError``, the command line's); catching this one catches them all.
    """
