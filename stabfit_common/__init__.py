"""Plumbing shared by every stabfit package: safe files and the readers and writers of all.

It sits below ``tracking``, ``fitting`` and ``synth`` (and the ``stabfit`` command line
above them) and imports none of them: the one base of every package's ``InputError``,
atomic writes, one writer per output, outputs that never land on an input, the checks of
input paths (FIFOs, devices, symlink loops), the one CSV table reader, the one TOML writer
and editor, the one list of image, video and film suffixes, options objects that check
themselves, worker processes that start and stop cleanly under Ctrl-C, and numba kernel caches keyed
to every module a kernel is made from.
"""

from stabfit_common._csv import (
    MAX_ANGLE_RAD,
    QUALITY_FLAGS,
    TRACKED_FLAGS,
    check_increasing,
    csv_chunks,
    read_csv_table,
)
from stabfit_common._errors import InputError
from stabfit_common._files import (
    OutputBusy,
    OutputExists,
    atomic_directory,
    check_input_file,
    check_input_path,
    check_not_input,
    check_writable,
    clean_stale,
    escape_line,
    file_mode,
    folder_mode,
    lock_path,
    make_temp_folder,
    output_lock,
    replace_folder,
    resolved_path,
    write_bytes_atomic,
    write_text_atomic,
    writing,
)
from stabfit_common._kernel_cache import kernel_stamp, key_caches, keyed_modules
from stabfit_common._options import (
    Rule,
    a_callable,
    boolean,
    checked_options,
    instance_of,
    non_negative,
    none,
    number_mapping,
    one_of,
    positive,
    whole,
)
from stabfit_common._suffixes import (
    FILM_SUFFIXES,
    IMAGE_FORMATS,
    IMAGE_SUFFIXES,
    PHANTOM_SUFFIXES,
    PHOTRON_SUFFIXES,
    VIDEO_SUFFIXES,
)
from stabfit_common._toml import (
    check_table_keys,
    replace_toml_tables,
    toml_document,
    toml_table,
    toml_value,
)
from stabfit_common._workers import (
    after_start,
    holding,
    ignore_interrupts,
    starting_workers,
    stop_pool,
)

__all__ = [
    "MAX_ANGLE_RAD",
    "FILM_SUFFIXES",
    "QUALITY_FLAGS",
    "TRACKED_FLAGS",
    "IMAGE_FORMATS",
    "IMAGE_SUFFIXES",
    "PHANTOM_SUFFIXES",
    "PHOTRON_SUFFIXES",
    "VIDEO_SUFFIXES",
    "InputError",
    "OutputBusy",
    "OutputExists",
    "Rule",
    "a_callable",
    "after_start",
    "holding",
    "ignore_interrupts",
    "starting_workers",
    "stop_pool",
    "boolean",
    "checked_options",
    "check_increasing",
    "check_table_keys",
    "atomic_directory",
    "check_input_file",
    "check_input_path",
    "check_not_input",
    "check_writable",
    "clean_stale",
    "csv_chunks",
    "escape_line",
    "file_mode",
    "folder_mode",
    "instance_of",
    "kernel_stamp",
    "key_caches",
    "keyed_modules",
    "lock_path",
    "make_temp_folder",
    "non_negative",
    "none",
    "number_mapping",
    "one_of",
    "output_lock",
    "read_csv_table",
    "positive",
    "replace_folder",
    "resolved_path",
    "replace_toml_tables",
    "toml_document",
    "toml_table",
    "toml_value",
    "write_bytes_atomic",
    "write_text_atomic",
    "whole",
    "writing",
]
