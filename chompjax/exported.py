"""Exported programs: the planner's largest jitted functions kept on disk as serialised
StableHLO (``jax.export``), so that a second run loads them instead of tracing and
lowering the Python again.

JAX's persistent compilation cache (``chompjax.enable_compilation_cache``) keeps compiled
executables, but every new process still traces and lowers each function before it can
look the executable up; for the step solver and the IK that is most of a second ``chompjax
plan`` (``docs/speed.md``). :func:`exported_jit` wraps a function like ``jax.jit``; the
first call with a new signature (the argument tree, every leaf's shape and dtype, the
static keyword arguments) exports it, writes ``<dir>/<name>-<hash>.jaxexport`` and
``.tree`` (the output's tree, pickled), and calls the exported program; later calls, in
this process or the next, call the stored program through ``jax.jit(exported.call)``,
whose compiled executable the persistent cache holds. The hash covers the signature, the
source of every chompjax module and the JAX version, so an edit or an upgrade exports
anew. Called under a transformation (a tracer among the arguments) the wrapper is the
plain ``jax.jit`` of the function. The store is on when the compilation cache is on
(the same folder, ``exported/`` inside it) and off otherwise.
"""

from __future__ import annotations

import functools
import hashlib
import os
import pickle
import tempfile

import jax
import jax.numpy as jnp
import numpy as np

_DIR: list = [None]            # the store's folder, None: off
_MEM: dict = {}                # signature hash -> (compiled call, output tree)
_SEEN: dict = {}               # (name, tree, specs, statics) -> the same, without hashing


def set_store(path: str | None) -> None:
    """Keep exported programs in ``path`` (created if missing); None turns the store off."""
    if path is not None:
        os.makedirs(path, exist_ok=True)
    _DIR[0] = path


@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    """Hash of every chompjax module's source and the JAX and jaxlib versions."""
    h = hashlib.sha256(f"{jax.__version__} {jax.lib.__version__}".encode())
    here = os.path.dirname(os.path.abspath(__file__))
    for name in sorted(os.listdir(here)):
        if name.endswith(".py"):
            with open(os.path.join(here, name), "rb") as f:
                h.update(name.encode() + f.read())
    return h.hexdigest()


def _spec(x) -> jax.ShapeDtypeStruct:
    """The abstract value of one argument leaf (Python scalars weakly typed, as jit sees
    them)."""
    if isinstance(x, (bool, int, float, complex)) and not isinstance(x, np.generic):
        a = jnp.asarray(x)
        return jax.ShapeDtypeStruct((), a.dtype, weak_type=not isinstance(x, bool))
    return jax.ShapeDtypeStruct(np.shape(x), jnp.asarray(x).dtype
                                if not hasattr(x, "dtype") else x.dtype)


def _leaf_key(x) -> tuple:
    """A cheap hashable stand-in for :func:`_spec` of one leaf (the in-memory lookup)."""
    if isinstance(x, (bool, int, float, complex)) and not isinstance(x, np.generic):
        return ((), type(x))
    return (np.shape(x), x.dtype if hasattr(x, "dtype") else type(x))


def _signature(name: str, treedef, specs, static: dict) -> str:
    text = repr((name, str(treedef), [(s.shape, str(s.dtype), s.weak_type) for s in specs],
                 sorted(static.items()), jax.config.jax_enable_x64, _source_hash()))
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def _export(fun, treedef, specs, static: dict):
    """Export ``fun`` for flat arguments of ``specs``: (Exported, output tree)."""
    out_tree = []

    def flat(*leaves):
        out = fun(*jax.tree_util.tree_unflatten(treedef, leaves), **static)
        flat_out, tree = jax.tree_util.tree_flatten(out)
        out_tree.append(tree)
        return flat_out

    exp = jax.export.export(jax.jit(flat))(*specs)
    return exp, out_tree[0]


def _write(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` at once (a temporary file renamed): no half file."""
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(path), suffix=".part")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def _load(fun, name: str, treedef, leaves, static: dict):
    """(compiled call, output tree) of a signature: from memory, the store, or exported."""
    seen = (name, treedef, tuple(map(_leaf_key, leaves)), tuple(sorted(static.items())))
    if seen in _SEEN:
        return _SEEN[seen]
    specs = [_spec(x) for x in leaves]
    key = _signature(name, treedef, specs, static)
    if key in _MEM:
        _SEEN[seen] = _MEM[key]
        return _MEM[key]
    base = os.path.join(_DIR[0], f"{name}-{key}")
    exp = tree = None
    try:
        with open(base + ".jaxexport", "rb") as f, open(base + ".tree", "rb") as g:
            exp, tree = jax.export.deserialize(bytearray(f.read())), pickle.load(g)
    except (OSError, ValueError, pickle.UnpicklingError, EOFError):
        exp = None
    if exp is None:
        exp, tree = _export(fun, treedef, specs, static)
        _write(base + ".tree", pickle.dumps(tree))
        _write(base + ".jaxexport", bytes(exp.serialize()))
    _MEM[key] = _SEEN[seen] = (jax.jit(exp.call), tree)
    return _MEM[key]


def exported_jit(fun=None, *, name: str | None = None):
    """``jax.jit(fun)`` whose programs are kept exported (module docstring). Keyword
    arguments are static (like ``static_argnames``); positional ones are traced."""
    if fun is None:
        return functools.partial(exported_jit, name=name)
    label = name or f"{fun.__module__}.{fun.__qualname__}"

    @functools.wraps(fun)
    def call(*args, **static):
        leaves, treedef = jax.tree_util.tree_flatten(args)
        if _DIR[0] is None or any(isinstance(x, jax.core.Tracer) for x in leaves):
            return _plain(fun, static)(*args)
        compiled, tree = _load(fun, label, treedef, leaves, static)
        return jax.tree_util.tree_unflatten(tree, compiled(*leaves))

    return call


@functools.lru_cache(maxsize=None)
def _plain_cached(fun, static_items: tuple):
    return jax.jit(functools.partial(fun, **dict(static_items)))


def _plain(fun, static: dict):
    """The plain ``jax.jit`` of ``fun`` with the static keyword arguments bound."""
    return _plain_cached(fun, tuple(sorted(static.items())))
