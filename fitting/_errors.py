import stabfit_common


class InputError(stabfit_common.InputError):
    """Bad input to fitting: the message names the file, row or key and what would fix it."""
