"""Calling compiled (numba) kernels from the 1 kHz loops at the cost of the kernel, not of the call.

Calling a numba function goes through its dispatcher, which finds the type of every argument
and looks the signature up on every call: ~40 ns an array argument here, 0.15-0.2 us a call
of the inner loop's or the plant's kernel (their arithmetic takes ~0.1-0.3 us). A loop that
calls the same kernel on the same arrays a million times can resolve the signature once and
call the compiled code's entry point directly; the results are the same to the bit (it is
the same machine code).

Binding costs typing the arguments once: numba types a structured dtype field by field each
time (`numba.np.numpy_support.from_struct_dtype`, ~3 ms for the plant's and sensors' records),
so an array's type is kept by what numba makes it of (`_typeof`); the vehicle's fused loop
rebinds its arrays on every new trajectory or command buffer (issue 23: 14 ms a bind before).
"""
from __future__ import annotations

import functools

import numba
import numpy as np
from numba.core import types

_ARRAY_TYPES: dict = {}


def _typeof(a):
    """`numba.typeof(a)`, an array's type kept by what numba builds it from (its dtype, ndim,
    layout and read-only flag: `numba.core.typing.typeof._typeof_ndarray`), a tuple's (named or
    not) built from its items' as numba builds it (`_typeof_tuple`)."""
    if type(a) is np.ndarray:
        flags = a.flags
        key = (a.dtype, a.dtype.isalignedstruct, a.ndim, flags.c_contiguous, flags.f_contiguous, flags.writeable)
        t = _ARRAY_TYPES.get(key)
        if t is None:
            t = _ARRAY_TYPES[key] = numba.typeof(a)
        return t
    if isinstance(a, tuple):
        return types.BaseTuple.from_types([_typeof(v) for v in a], type(a))
    return numba.typeof(a)


def entry_point(fn, *example_args):
    """The compiled code of numba function `fn` for the types of `example_args`.

    Compiles (or loads from numba's cache) `fn` for exactly those types. The entry point
    still converts each argument, but does not check its type: the caller must pass
    arguments of the same types as the examples (same dtype, ndim, layout, read-only flag;
    ints as ints), which a loop passing the same arrays every call does by construction.
    A function that is not a numba dispatcher is returned as it is.
    """
    compile_for = getattr(fn, "compile", None)
    if compile_for is None:
        return fn
    return compile_for(tuple(_typeof(a) for a in example_args))


def bound(fn, *args, then=()):
    """A callable running `fn(*args, *rest)` through its entry point: `rest` are the
    arguments of each call, `then` examples of them (their types); none by default.

    `functools.partial` of a built-in calls it from C: no Python frame per call. The arrays
    in `args` are bound, not copied; the kernel reads and writes them in place.
    """
    return functools.partial(entry_point(fn, *args, *then), *args)
