"""TOML out: the one writer of values and commented tables, the one editor of a rig.toml.

Every TOML file stabfit writes (rig.toml, camera.toml) goes through here, on tomlkit: it
escapes strings (quotes, backslashes, newlines, control characters), writes floats that read
back to the same bits, and edits an existing file while keeping the user's comments and every
table it is not told to replace. A non-finite number has no place in these files and is
refused, naming the key, instead of being written as ``nan``/``inf``. Read back, a table's
keys are checked the one way of :func:`check_table_keys`.
"""

import math
import tomllib
from collections.abc import Mapping, Sequence


def _plain(value, key):
    """``value`` as the plain Python types TOML holds (numpy scalars and arrays included)."""
    if hasattr(value, "tolist") and not isinstance(value, str):
        value = value.tolist()  # numpy scalar or array
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(
                f"{key}: cannot write the non-finite number {value!r} to TOML; "
                "leave the key out or give a finite value"
            )
        return value
    if isinstance(value, Sequence):
        return [_plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"{key}: cannot write {type(value).__name__} to TOML")


def toml_value(value, key="value"):
    """A Python value as one TOML literal.

    Parameters
    ----------
    value : bool, int, float, str, or a (nested) sequence or ndarray of them
    key : str
        Named in the error when ``value`` cannot be written.

    Returns
    -------
    str
        The literal; a float reads back to the same bits, a string is escaped.

    Raises
    ------
    ValueError
        For a NaN or infinite number anywhere in ``value``.
    TypeError
        For a type TOML cannot hold.
    """
    import tomlkit  # here, not at import: the command line's --help stays light

    return tomlkit.item(_plain(value, key)).as_string()


def toml_table(values, notes=None, note=None):
    """A TOML table of ``values`` with a comment after each key named in ``notes``.

    Parameters
    ----------
    values : mapping of str to value
        Keys in the order they are written; values as for :func:`toml_value`.
    notes : mapping of str to str, optional
        The trailing comment of a key.
    note : str, optional
        The comment on the table's header line.

    Returns
    -------
    tomlkit.items.Table
    """
    import tomlkit

    notes = notes or {}
    table = tomlkit.table()
    for key, value in values.items():
        item = tomlkit.item(_plain(value, key))
        if notes.get(key):
            item.comment(notes[key])
        table.add(key, item)
    if note:
        table.comment(note)
    return table


def toml_document(tables, header=()):
    """A TOML document as text: comment lines, then the tables in order.

    Parameters
    ----------
    tables : sequence of (str, table or sequence of tables)
        Dotted names (``"camera.calibration"``, ``"marks.model"``) with a table from
        :func:`toml_table`, or a sequence of them for an array of tables (``[[marks.model]]``).
    header : sequence of str
        Comment lines at the top (without the ``#``).

    Returns
    -------
    str
    """
    import tomlkit

    doc = tomlkit.document()
    for line in header:
        doc.add(tomlkit.comment(line))
    if header and tables:
        doc.add(tomlkit.nl())
    for name, table in tables:
        *parents, last = name.split(".")
        container = doc
        for part in parents:
            if part not in container:
                container.add(part, tomlkit.table(is_super_table=True))
            container = container[part]
        if isinstance(table, Mapping):
            container.add(last, table)
        else:
            array = tomlkit.aot()
            for row in table:
                array.append(row)
            container.add(last, array)
    return tomlkit.dumps(doc)


def replace_toml_tables(text, drop, new_text, drop_comments=(), note=()):
    """A TOML file's text with some top-level tables replaced and everything else kept.

    Parameters
    ----------
    text : str
        The existing file (it must parse).
    drop : sequence of str
        Top-level table names to remove, with all their sub-tables and arrays of tables.
    new_text : str
        TOML text with the replacement tables, appended at the end.
    drop_comments : sequence of str
        Whole comment lines starting with one of these are removed too (a header the new
        text brings again).
    note : sequence of str
        Comment lines put before ``new_text``.

    Returns
    -------
    str
        Every other table, key and comment as the user wrote them, then the new tables.

    Raises
    ------
    RuntimeError
        When the result does not read back to the old tables plus the new ones (a bug).
    """
    import tomlkit

    doc = tomlkit.parse(text)
    for key in drop:
        if key in doc:
            doc.remove(key)
    kept = [
        line
        for line in tomlkit.dumps(doc).splitlines()
        if not (drop_comments and line.lstrip().startswith(tuple(drop_comments)))
    ]
    while kept and not kept[-1].strip():
        kept.pop()
    out = ("\n".join(kept) + "\n\n") if kept else ""
    out += "".join(f"# {line}\n" for line in note)
    out += new_text
    old, new, added = tomllib.loads(text), tomllib.loads(out), tomllib.loads(new_text)
    for key in set(old) | set(new):
        expected = added[key] if key in added else None if key in drop else old.get(key)
        if new.get(key) != expected:
            raise RuntimeError(f"TOML rewrite changed table [{key}]")  # a bug, not input
    return out


__all__ = ["replace_toml_tables", "toml_document", "toml_table", "toml_value"]


def check_table_keys(table, allowed, required, where, error=ValueError):
    """Refuse a key ``table`` does not allow, then a required key it lacks (rig.md's tables).

    Parameters
    ----------
    table : dict
        A table read from TOML.
    allowed, required : sequence of str
        The keys it may hold, and those it must.
    where : str
        Names the table for the message (``"rig.toml: [camera]"``).
    error : type, optional
        The exception raised (the calling package's ``InputError``).
    """
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise error(f"{where}: unknown key {unknown[0]!r}; allowed keys are {list(allowed)}")
    for key in required:
        if key not in table:
            raise error(f"{where}: missing key {key!r}; see docs/rig.md")
