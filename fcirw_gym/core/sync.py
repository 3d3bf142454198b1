"""Lock-free hand-off of a batch's chunks between threads (compiled, GIL-free).

A *control block* (``new_control()``: int64 slots, each on a cache line of its own) carries one
batch at a time from the stepping thread to the worker threads of ``env.vector_env``:

- ``GENERATION``: the batch's number, raised by ``publish`` to start a batch;
- ``CLAIM``: the next chunk to take, tagged with the generation (``generation << 32 | chunk``) so
  that a thread still serving an earlier batch can never take a chunk of a later one;
- ``DONE``: chunks finished in the current batch;
- ``VERSION``: which set of arrays the batch runs on (a thread holding other arrays must not
  take its chunks); ``STOP`` and ``FAILED``: flags.

Why polling at all: on a virtual machine a thread woken from a blocking wait (futex) started its
share of the batch ~0.5 ms late, a third of a 64-car batch step (docs/performance.md, ninth
round). A worker that waits for the next batch by polling ``GENERATION`` for a bounded time
starts within a microsecond; between polls it calls sched_yield, so any other runnable thread
gets the CPU while the CPU itself never goes idle. The atomics are LLVM's (acquire loads,
release stores, compare-and-swap), so the hand-off is correct on any memory model, not only
x86's.
"""

from __future__ import annotations

import platform
import sys

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

# Slots 64 bytes apart: a thread polling one slot does not share a cache line with the others.
GENERATION = 0
CLAIM = 8
DONE = 16
VERSION = 24
STOP = 32
FAILED = 40
CONTROL_SIZE = 48
#: Generations are numbered modulo this (they are only compared for equality; 31 bits leave the
#: chunk index 32 bits of CLAIM).
GENERATION_MODULUS = 1 << 31
_CHUNK_MASK = (1 << 32) - 1

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686", "x86")
# sched_yield is POSIX (Linux, macOS); elsewhere the poll only hints the processor.
_SCHED_YIELD = sys.platform != "win32"


def new_control() -> np.ndarray:
    """A zeroed control block (generation 0: no batch published yet)."""
    return np.zeros(CONTROL_SIZE, dtype=np.int64)


def _slot(context, builder, aryty, ary, idx):
    a = context.make_array(aryty)(context, builder, ary)
    return cgutils.get_item_pointer(context, builder, aryty, a, [idx], wraparound=False)


@intrinsic
def load_acquire(typingctx, ary, idx):
    """ary[idx] (int64) read with acquire ordering."""

    def codegen(context, builder, sig, args):
        return builder.load_atomic(_slot(context, builder, sig.args[0], *args), "acquire", 8)

    return types.int64(ary, idx), codegen


@intrinsic
def store_release(typingctx, ary, idx, value):
    """ary[idx] = value (int64) with release ordering."""

    def codegen(context, builder, sig, args):
        ptr = _slot(context, builder, sig.args[0], args[0], args[1])
        builder.store_atomic(args[2], ptr, "release", 8)
        return context.get_dummy_value()

    return types.void(ary, idx, value), codegen


@intrinsic
def fetch_add(typingctx, ary, idx, value):
    """ary[idx] += value atomically (sequentially consistent); returns the old value."""

    def codegen(context, builder, sig, args):
        ptr = _slot(context, builder, sig.args[0], args[0], args[1])
        return builder.atomic_rmw("add", ptr, args[2], "seq_cst")

    return types.int64(ary, idx, value), codegen


@intrinsic
def compare_and_swap(typingctx, ary, idx, expected, new):
    """ary[idx] = new if it equals expected, atomically; True if it did."""

    def codegen(context, builder, sig, args):
        ptr = _slot(context, builder, sig.args[0], args[0], args[1])
        pair = builder.cmpxchg(ptr, args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(pair, 1)

    return types.boolean(ary, idx, expected, new), codegen


@intrinsic
def yield_processor(typingctx):
    """sched_yield(): lets any other runnable thread have this CPU, without leaving the CPU
    idle (an idle virtual CPU is what makes a wake-up slow); x86 ``pause`` where there is no
    sched_yield."""

    def codegen(context, builder, sig, args):
        if _SCHED_YIELD:
            fnty = ir.FunctionType(ir.IntType(32), [])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "sched_yield")
            builder.call(fn, [])
        elif _X86:
            fnty = ir.FunctionType(ir.VoidType(), [])
            pause = cgutils.get_or_insert_function(builder.module, fnty, "llvm.x86.sse2.pause")
            builder.call(pause, [])
        return context.get_dummy_value()

    return types.void(), codegen


@njit(cache=True, nogil=True)
def publish(ctl, generation, version):
    """Start batch `generation` (0 < generation < GENERATION_MODULUS) on arrays `version`."""
    store_release(ctl, VERSION, version)
    store_release(ctl, DONE, 0)
    store_release(ctl, FAILED, 0)
    store_release(ctl, CLAIM, generation << 32)
    store_release(ctl, GENERATION, generation)


@njit(cache=True, nogil=True, inline="always")
def claim_chunk(ctl, generation, n_chunks):
    """Take the next chunk of batch `generation`: its index, or -1 when none is left (or the
    control block has moved on to another batch)."""
    while True:
        v = load_acquire(ctl, CLAIM)
        k = v & _CHUNK_MASK
        if (v >> 32) != generation or k >= n_chunks:
            return -1
        if compare_and_swap(ctl, CLAIM, v, v + 1):
            return k


@njit(cache=True, nogil=True)
def close_claims(ctl, generation, n_chunks):
    """No more chunks of batch `generation` are handed out; returns how many had been taken."""
    while True:
        v = load_acquire(ctl, CLAIM)
        if (v >> 32) != generation:
            return 0
        if compare_and_swap(ctl, CLAIM, v, (generation << 32) | n_chunks):
            return min(v & _CHUNK_MASK, n_chunks)


@njit(cache=True, nogil=True, inline="always")
def next_generation(ctl, generation, spins):
    """Poll GENERATION up to `spins` times while it equals `generation`; returns its value."""
    g = generation
    for _ in range(spins):
        g = load_acquire(ctl, GENERATION)
        if g != generation:
            break
        yield_processor()
    return g


@njit(cache=True, nogil=True)
def wait_done(ctl, n_chunks, spins):
    """Poll until DONE reaches n_chunks (True), FAILED is set or `spins` polls pass (False)."""
    for _ in range(spins):
        if load_acquire(ctl, DONE) >= n_chunks:
            return True
        if load_acquire(ctl, FAILED) != 0:
            return False
        yield_processor()
    return load_acquire(ctl, DONE) >= n_chunks


@njit(cache=True, nogil=True)
def load(ctl, slot):
    """ctl[slot] read with acquire ordering (for Python callers)."""
    return load_acquire(ctl, slot)


@njit(cache=True, nogil=True)
def set_flag(ctl, slot):
    store_release(ctl, slot, 1)


@njit(cache=True, nogil=True)
def spin(ctl, spins):
    """Poll GENERATION `spins` times unless it changes (to calibrate polls per second)."""
    return next_generation(ctl, load_acquire(ctl, GENERATION), spins)
