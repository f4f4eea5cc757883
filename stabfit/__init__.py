"""The ``stabfit`` command line: a thin layer over ``tracking``, ``fitting`` and ``synth``."""

__all__ = ["main"]


def main(argv=None):
    """Run the ``stabfit`` command line (see ``stabfit --help``)."""
    from stabfit.cli import main as _main

    return _main(argv)
