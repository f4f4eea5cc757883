"""numba's on-disk kernel cache, keyed to every source file the machine code comes from.

numba keys each cached kernel (``@numba.njit(cache=True)``) to the text of its own source
file alone. A kernel that calls a kernel of another module, inlines it or reads a
constant from it keeps its old machine code when only that other module changes (after a
``git pull`` into an editable install, say) and computes with the old code, in silence:
an integrator in ``fitting/_integrate.py`` whose substeps in ``fitting/_rk4.py`` were
edited runs the substeps of before. :func:`key_caches` keys every cached kernel of a
module to one hash of the module and of all the modules its kernels are made from, so an
edit of any of them compiles them afresh.
"""

import sys
import warnings
from pathlib import Path


def kernel_stamp(sources):
    """The cache key of kernels compiled from ``sources``: (module name, file) pairs, in order.

    Each file enters with its module's name and its length, so that no two different sets
    of sources (text moved from one file to the next, say) give the same key.
    """
    import hashlib  # here: the command line imports this module to answer --help

    digest = hashlib.sha256()
    for name, path in sources:
        text = Path(path).read_bytes()
        digest.update(f"{name}\0{len(text)}\0".encode())
        digest.update(text)
    return digest.digest()


def keyed_modules(name, modules):
    """The modules whose sources key the kernels of module ``name``, in hashing order."""
    return sorted({name, *modules})


def key_caches(namespace, *modules):
    """Key the cached kernels of a module to its source and to that of ``modules``.

    Call it at the end of a kernel module as ``key_caches(globals(), "pkg._other", ...)``,
    naming every module of the project the module imports, directly or through them (their
    kernels, the functions it compiles and the constants it reads go into its machine
    code). Every cached kernel the module defines then keeps its machine code only while
    none of those files changes.

    Returns
    -------
    int
        How many kernels were keyed.
    """
    own = namespace["__name__"]
    stamp = kernel_stamp(
        (name, namespace["__file__"] if name == own else sys.modules[name].__file__)
        for name in keyed_modules(own, modules)
    )
    # the kernels it imported are keyed where they are defined (keyed here too, they would
    # change key with the modules a process happens to import, and compile every time)
    imported = {id(v) for name in modules for v in vars(sys.modules[name]).values()}
    keyed = 0
    for value in list(namespace.values()):
        if id(value) in imported:
            continue
        # a cached dispatcher's index file (numba.core.caching.IndexDataCacheFile) holds the
        # stamp it writes beside the machine code and compares on loading; a dispatcher
        # without a cache has a NullCache, and anything else neither
        index = getattr(getattr(value, "_cache", None), "_cache_file", None)
        if index is None:
            continue
        if not hasattr(index, "_source_stamp"):
            warnings.warn(
                "this numba keeps its kernel cache differently: a kernel may run stale code "
                f"after an edit of a module it calls ({namespace['__name__']}); delete the "
                "__pycache__ folders after updating the sources",
                RuntimeWarning,
                stacklevel=2,
            )
            return keyed
        index._source_stamp = stamp
        keyed += 1
    return keyed
