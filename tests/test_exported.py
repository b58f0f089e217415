"""Exported programs (chompjax.exported): the same results as jax.jit, stored once, loaded
by the next run without exporting again, and plain jit under transformations."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from chompjax import exported
from chompjax.functional import ChompParams


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class _Pair:
    a: jax.Array
    b: jax.Array
    mode: str = dataclasses.field(default="sum", metadata={"static": True})


def _fun(p: _Pair, scale, *, power: int):
    out = p.a ** power * scale
    return {"out": out if p.mode == "sum" else -out, "total": jnp.sum(p.b) + scale}


@pytest.fixture
def store(tmp_path):
    old = exported._DIR[0]
    exported.set_store(str(tmp_path / "exported"))
    exported._MEM.clear()
    exported._SEEN.clear()
    yield tmp_path / "exported"
    exported.set_store(old)
    exported._MEM.clear()
    exported._SEEN.clear()


def test_exported_equals_jit_is_stored_and_loaded_without_exporting(store, monkeypatch):
    f = exported.exported_jit(_fun, name="fun")
    p = _Pair(jnp.arange(3.0), jnp.ones((2, 2), jnp.float32), mode="neg")
    got = f(p, 2.0, power=3)
    want = jax.jit(_fun, static_argnames="power")(p, 2.0, power=3)
    for k in want:
        np.testing.assert_array_equal(np.asarray(got[k]), np.asarray(want[k]))
        assert got[k].dtype == want[k].dtype
    files = sorted(os.listdir(store))
    assert len(files) == 2 and files[0].startswith("fun-")
    # a new process: nothing in memory; the stored program is loaded, not exported again
    exported._MEM.clear()
    exported._SEEN.clear()
    monkeypatch.setattr(exported, "_export", lambda *a: pytest.fail("exported again"))
    again = f(p, 2.0, power=3)
    np.testing.assert_array_equal(np.asarray(again["out"]), np.asarray(want["out"]))
    # another static value or shape is another program
    monkeypatch.undo()
    f(p, 2.0, power=2)
    f(_Pair(jnp.arange(4.0), p.b), 2.0, power=3)
    assert len(os.listdir(store)) == 6


def test_exported_under_jit_and_grad_and_with_the_store_off(store):
    f = exported.exported_jit(_fun, name="fun")
    p = _Pair(jnp.arange(3.0), jnp.ones(2))
    g = jax.grad(lambda a: f(_Pair(a, p.b), 2.0, power=2)["out"].sum())(p.a)
    np.testing.assert_allclose(np.asarray(g), 4.0 * np.arange(3.0))
    assert os.listdir(store) == []                     # traced calls are plain jit
    exported.set_store(None)
    np.testing.assert_allclose(np.asarray(f(p, 1.0, power=1)["out"]), np.arange(3.0))


def test_the_exported_step_solver_is_solve_step(pr2_step, store):
    from chompjax.ring_step import solve_step
    from chompjax.task import _solve_program

    params = ChompParams(n=20, max_iters=8, dtype="float64")
    a, b = _solve_program(pr2_step, params), solve_step(pr2_step, params)
    for name in ("trajectory", "objective", "energy_cost", "max_deformation"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                      np.asarray(getattr(b, name)), err_msg=name)
    assert int(a.iterations) == int(b.iterations)
    assert any(f.startswith("solve_step-") for f in os.listdir(store))
