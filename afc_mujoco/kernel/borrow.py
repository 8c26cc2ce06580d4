"""`borrowed`: the compiled loop's arrays without numba's reference counts, for the length of one call.

numba counts the owners of every array it handles: each view taken, each array read from a tuple, each
law's argument may raise and lower a count (`NRT_incref`/`NRT_decref`), where its pruning pass does not
cancel the pair. Each is a locked (atomic) instruction; a one-arm AFC step made 168 of them, and makes
none with its arrays borrowed (benchmarks/loop_refcounts.py). The loop's arrays all come from the Python caller,
which owns them until the call returns, so inside the call nothing needs counting: `borrowed(x)` is x with
every array in it (in tuples, in named tuples, at any depth) seen as not owned by numba (no meminfo, as an
array numba makes from a bare pointer with `numba.carray`). Counting one of those is a test of a null
pointer; arrays the loop allocates itself are counted as before. Nothing of the arrays' contents changes.
"""

from __future__ import annotations

from typing import Any

from numba.core import cgutils, types
from numba.extending import intrinsic


def _strip(context: Any, builder: Any, typ: Any, value: Any) -> Any:
    """value with the meminfo (and the Python parent) of every array in it null; other values incref'd, as
    an intrinsic returns a new reference."""
    if isinstance(typ, types.Array):
        array = context.make_array(typ)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        array.parent = cgutils.get_null_value(array.parent.type)
        return array._getvalue()
    if isinstance(typ, (types.UniTuple, types.Tuple, types.NamedUniTuple, types.NamedTuple)):
        out = value
        for i, element in enumerate(typ.types):
            stripped = _strip(context, builder, element, builder.extract_value(value, i))
            out = builder.insert_value(out, stripped, i)
        return out
    context.nrt.incref(builder, typ, value)
    return value


@intrinsic
def borrowed(typingctx: Any, value: types.Type) -> Any:
    """value (an array, a tuple of anything) with its arrays not reference-counted: valid while the caller
    that owns them has not returned."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return _strip(context, builder, signature.args[0], args[0])
    return value(value), codegen
