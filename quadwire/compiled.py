"""Calling compiled (numba) kernels from the 1 kHz loops at the cost of the kernel, not of the call.

Calling a numba function goes through its dispatcher, which finds the type of every argument
and looks the signature up on every call: ~40 ns an array argument here, 0.15-0.2 us a call
of the inner loop's or the plant's kernel (their arithmetic takes ~0.1-0.3 us). A loop that
calls the same kernel on the same arrays a million times can resolve the signature once and
call the compiled code's entry point directly; the results are the same to the bit (it is
the same machine code).
"""
from __future__ import annotations

import functools

import numba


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
    return compile_for(tuple(numba.typeof(a) for a in example_args))


def bound(fn, *args, then=()):
    """A callable running `fn(*args, *rest)` through its entry point: `rest` are the
    arguments of each call, `then` examples of them (their types); none by default.

    `functools.partial` of a built-in calls it from C: no Python frame per call. The arrays
    in `args` are bound, not copied; the kernel reads and writes them in place.
    """
    return functools.partial(entry_point(fn, *args, *then), *args)
