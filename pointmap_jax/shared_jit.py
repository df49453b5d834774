"""One compiled program for jitted closures that trace to the same computation.

JAX keeps a jitted function's executables per Python function object in memory, and per serialised module on
disk. Two closures over different but computationally equivalent objects (the collector's and the evaluator's
kitchens differ in palettes and camera jitter, which the rollout program never reads) trace to the same
computation, yet the second compiles again: in memory they are different functions, and their serialised modules
differ in how JAX deduplicates equal sub-jaxprs, which depends on what the process traced before, so the
persistent cache misses too. On the kitchens' rollout program that second compile costs 30-80 s of a 2-core
CPU (cold, measured in the test suite).

`SharedJit` traces on the first call per argument signature, digests the jaxpr by structure (sub-jaxprs by
content, variables by position, constants by value) and sends the call to the first jitted function that traced
to that digest, whose compiled executable then serves both.
"""

import hashlib
import threading
import weakref
from collections.abc import Callable

import jax
import numpy as np
from jax.extend import core

# digest of a traced computation -> the first jitted function traced to it, while something still holds it (its
# SharedJit, or another routed to it): a process that builds many kitchens does not keep them all alive
_BY_DIGEST: weakref.WeakValueDictionary[str, Callable] = weakref.WeakValueDictionary()
_LOCK = threading.Lock()


def jaxpr_digest(jaxpr) -> str:
    """A hex digest equal for two jaxprs (`core.Jaxpr` or `core.ClosedJaxpr`) that describe the same computation:
    primitives, parameters, avals and the dataflow between them, constants by value. Independent of variable
    names and of whether equal sub-jaxprs are one object or two. Parameters are digested by their repr (JAX's
    parameter objects print their fields); those whose repr is an address (Python functions, opaque objects)
    enter by identity, so they can only make two digests differ."""
    return _digest(jaxpr, {})


def _digest(jaxpr, memo: dict[int, str]) -> str:
    if id(jaxpr) in memo:
        return memo[id(jaxpr)]
    consts = getattr(jaxpr, "consts", ())
    inner = jaxpr.jaxpr if isinstance(jaxpr, core.ClosedJaxpr) else jaxpr
    h = hashlib.sha256()
    numbers: dict = {}

    def var(v) -> str:
        if isinstance(v, core.Literal):
            return f"lit({v.val!r}:{v.aval})"
        return f"v{numbers.setdefault(v, len(numbers))}:{v.aval}"

    h.update(repr([var(v) for v in inner.constvars]).encode())
    h.update(repr([var(v) for v in inner.invars]).encode())
    for eqn in inner.eqns:
        params = sorted((k, _param(p, memo)) for k, p in eqn.params.items())
        h.update(repr((eqn.primitive.name, [var(v) for v in eqn.invars], params, [var(v) for v in eqn.outvars]))
                 .encode())  # fmt: skip
    h.update(repr([var(v) for v in inner.outvars]).encode())
    for c in consts:
        _update_array(h, c)
    memo[id(jaxpr)] = digest = h.hexdigest()
    return digest


def _update_array(h, value) -> None:
    array = np.asarray(value)
    h.update(f"{array.shape}{array.dtype}".encode())
    h.update(np.ascontiguousarray(array).tobytes())


def _param(p, memo: dict[int, str]):
    if isinstance(p, (core.Jaxpr, core.ClosedJaxpr)):
        return ("jaxpr", _digest(p, memo))
    if isinstance(p, (tuple, list)):
        return tuple(_param(x, memo) for x in p)
    if isinstance(p, dict):
        return tuple(sorted((str(k), _param(v, memo)) for k, v in p.items()))
    if isinstance(p, (np.ndarray, jax.Array)):
        h = hashlib.sha256()
        _update_array(h, p)
        return ("array", h.hexdigest())
    text = repr(p)
    if " at 0x" in text or (callable(p) and text.startswith("<")):  # a function or an object without a value repr
        return ("object", text, id(p))
    return text


def _signature(args) -> tuple:
    """What a trace depends on: the pytree structure and each leaf's aval (placement does not enter the jaxpr;
    the jitted function that the call is routed to handles it as usual)."""
    leaves, tree = jax.tree.flatten(args)
    return tree, tuple(jax.typeof(x) for x in leaves)


class SharedJit:
    """`jax.jit(fn)` that shares its compiled program with every other `SharedJit` whose call traces to the same
    computation (see the module docstring). Called like the jitted function; positional arguments only."""

    def __init__(self, fn: Callable) -> None:
        self.jitted = jax.jit(fn)
        self._route: dict[tuple, Callable] = {}

    def __call__(self, *args):
        signature = _signature(args)
        target = self._route.get(signature)
        if target is None:
            digest = jaxpr_digest(self.jitted.trace(*args).jaxpr)
            with _LOCK:
                target = _BY_DIGEST.setdefault(digest, self.jitted)
            self._route[signature] = target
        return target(*args)
