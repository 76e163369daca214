"""
Views for the compiled kernels that skip numba's reference counting: `borrowed_row` and `borrowed`.

`array[w]` in compiled code makes a view that holds a reference to the array's memory: an atomic
increment when it is made and an atomic decrement when it goes, which numba's reference-count
pruning removes only in simple control flow. The kernels make dozens of such views per world and
step (`traffic.position[w]`, `neighbours[w]` …), and in the predictor those atomics were the largest
single cost of NIDM's `predict` (a perf profile, session 23). `borrowed_row(array, w)` is the same view
without a reference of its own (no meminfo, like an array numba wraps around a raw pointer): it is
valid while `array` is, which holds wherever the kernels use it (a view made and used inside one
call on arrays its caller owns). Never return one, or store it where it outlives the call.
"""

from __future__ import annotations

from typing import Any, Callable, cast

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def _borrowed_row(typingctx: Any, array: types.Array, index: types.Integer) -> Any:
    """
    Return `array[index]` (0 ≤ index < len(array), not checked, as numba's own indexing) without a reference.

    `array` (n, ...) of any dimension ≥ 2 and layout; the row keeps its dimensions, strides and dtype,
    and is C-contiguous where `array` is.
    """
    if not isinstance(array, types.Array) or array.ndim < 2 or not isinstance(index, types.Integer):
        return None
    row_type = types.Array(array.dtype, array.ndim - 1, 'C' if array.layout == 'C' else 'A', readonly=not array.mutable)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        source = make_array(signature.args[0])(context, builder, value=args[0])
        shape = cgutils.unpack_tuple(builder, source.shape)
        strides = cgutils.unpack_tuple(builder, source.strides)
        offset = builder.mul(context.cast(builder, args[1], signature.args[1], types.intp), strides[0])
        data = builder.bitcast(builder.gep(builder.bitcast(source.data, cgutils.voidptr_t), [offset]),
                               source.data.type)
        row = make_array(row_type)(context, builder)
        populate_array(row, data=data, shape=shape[1:], strides=strides[1:], itemsize=source.itemsize,
                       meminfo=None)
        return row._getvalue()

    return row_type(array, index), codegen


borrowed_row = cast(Callable[[Any, int], Any], _borrowed_row)
"""`array[index]` in compiled code without a reference of its own (see the module's docstring)."""


def _borrow(context: Any, builder: Any, value_type: Any, value: Any) -> Any:
    """Return the value with every array in it (itself, or a tuple's members, recursively) without its meminfo."""
    if isinstance(value_type, types.Array):
        source = make_array(value_type)(context, builder, value=value)
        view = make_array(value_type)(context, builder)
        populate_array(view, data=source.data, shape=cgutils.unpack_tuple(builder, source.shape),
                       strides=cgutils.unpack_tuple(builder, source.strides), itemsize=source.itemsize, meminfo=None)
        return view._getvalue()
    if isinstance(value_type, types.BaseTuple):
        members: list[Any] = list(cast(Any, value_type))  # the members' types
        for k, member in enumerate(members):
            value = builder.insert_value(value, _borrow(context, builder, member, builder.extract_value(value, k)), k)
    return value


@intrinsic
def _borrowed(typingctx: Any, value: Any) -> Any:
    """`value` (an array, or a tuple or NamedTuple of arrays and scalars) with every array borrowed."""
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return _borrow(context, builder, signature.args[0], args[0])

    return value(value), codegen


borrowed = cast(Callable[[Any], Any], _borrowed)
"""
`borrowed(value)`: the same arrays (an array, or every array of a tuple or NamedTuple, nested ones too)
without references of their own. For a compiled function's arguments, which its Python caller holds for
the whole call: borrow them once at the top, and no call or view below counts references to them. Never
borrow an array the function allocated itself (numba frees it after its last use, the borrowed copy
still pointing at it).
"""

__all__ = ['borrowed', 'borrowed_row']
