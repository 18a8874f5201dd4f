"""lemsim.jitcache: executables cached on disk under a key that needs no trace.

Each test compiles small functions only (a few ms each); the checks are against plain
``jax.jit`` (a second, independent path to the same numbers) and JAX's own trace events.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import monitoring

from lemsim import frames, jitcache


def _f(x, y):
    """sqrt and a division: the kernels XLA CPU names (the "wrapped_sqrt" case in jitcache.py)."""
    return jnp.sqrt(x) / (1.0 + y), jnp.sum(x * y)


@pytest.fixture()
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("LEMSIM_JIT_CACHE", str(tmp_path))
    return tmp_path


_traces: list[str] = []
monitoring.register_event_duration_secs_listener(
    lambda event, d, **kw: _traces.append(kw.get("fun_name", "")) if event.endswith("jaxpr_trace_duration") else None)


def test_a_new_process_loads_the_executable_without_tracing_and_gets_the_same_bits(folder):
    x = jnp.linspace(0.5, 4.0, 7)
    y = jnp.arange(7.0)
    expected = jax.jit(_f)(x, y)           # also fills JAX's persistent cache: the miss below hits it
    jax.clear_caches()                     # (not JAX's in-memory copy)
    first = jitcache.CachedFunction(_f)
    got1 = first(x, y)
    assert first.misses == 1 and len(list(folder.glob("*.jitcache"))) == 1
    second = jitcache.CachedFunction(_f)        # as a fresh process: nothing in memory
    _traces.clear()
    got2 = second(x, y)
    assert second.hits == 1 and second.misses == 0
    assert not any("_f" in name for name in _traces), _traces
    for a, b, c in zip(expected, got1, got2):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(a), np.asarray(c))
    np.testing.assert_allclose(np.asarray(got2[0]), np.sqrt(np.asarray(x)) / (1.0 + np.asarray(y)), rtol=1e-15)


def test_an_executable_jax_holds_in_memory_is_not_written(folder):
    """It may have come from JAX's persistent cache without its bytes, and a copy would not load."""
    x = jnp.linspace(1.0, 2.0, 6)
    expected = jax.jit(_f)(x, x)
    fn = jitcache.CachedFunction(_f)
    got = fn(x, x)
    assert fn.misses == 1 and not list(folder.glob("*.jitcache"))
    np.testing.assert_array_equal(np.asarray(got[0]), np.asarray(expected[0]))
    jax.clear_caches()
    again = jitcache.CachedFunction(_f)
    again(x, x)                            # the next "process": written now, and it loads
    assert len(list(folder.glob("*.jitcache"))) == 1
    third = jitcache.CachedFunction(_f)
    np.testing.assert_array_equal(np.asarray(third(x, x)[0]), np.asarray(expected[0]))
    assert third.hits == 1


def test_other_shapes_dtypes_weak_types_or_static_keys_are_other_entries(folder):
    jax.clear_caches()                                 # JAX's in-memory copies are not written
    fn = jitcache.CachedFunction(_f)
    fn(jnp.ones(3), jnp.ones(3))
    fn(jnp.ones(4), jnp.ones(4))                       # shape
    fn(jnp.ones(3, jnp.float32), jnp.ones(3, jnp.float32))   # dtype
    fn(jnp.ones(3), 1.0)                               # a weakly typed scalar
    jax.clear_caches()
    jitcache.CachedFunction(_f, static=("other",))(jnp.ones(3), jnp.ones(3))
    assert fn.misses == 4 and fn.hits == 0
    assert len(list(folder.glob("*.jitcache"))) == 5
    k1, _ = jitcache.call_key("f", None, ((jnp.ones(3), jnp.ones(3)), {}))
    k2, _ = jitcache.call_key("f", None, ((jnp.ones(3), jnp.ones(3)), {}))
    k3, _ = jitcache.call_key("f", None, ((jnp.ones(3), jnp.ones(3) * 2.0), {}))   # values are not in the key
    assert k1 == k2 == k3


def test_under_a_transformation_it_is_plain_jit(folder):
    fn = jitcache.jit(frames.body_dcm)
    angles = jnp.array([[0.1, 0.2, 0.3], [0.4, -0.5, 0.6]])
    batched = jax.vmap(lambda a: fn(a[0], a[1], a[2]))(angles)
    for a, m in zip(angles, batched):
        np.testing.assert_array_equal(np.asarray(m), np.asarray(jax.jit(frames.body_dcm)(a[0], a[1], a[2])))
    assert not list(folder.glob("*.jitcache"))              # nothing compiled outside the trace


def test_start_compiles_in_a_thread_and_the_call_uses_that_executable(folder):
    def _g(x):                                   # new to this process: nothing of it in any cache
        return jnp.cos(x) * 3.0 + jnp.sum(x)

    compiled_in: list[str] = []

    def on_compile(event, d, **kw):
        if event.endswith("backend_compile_duration") and "_g" in kw.get("fun_name", ""):
            compiled_in.append(threading.current_thread().name)

    monitoring.register_event_duration_secs_listener(on_compile)
    x = jnp.linspace(0.0, 1.0, 5)
    fn = jitcache.CachedFunction(_g, name="test._g")
    wait = fn.start(x)
    wait()
    assert fn.misses == 1 and compiled_in and compiled_in[0].startswith("lemsim-compile")
    got = fn(x)
    assert fn.misses == 1 and fn.hits == 0 and len(compiled_in) == 1      # no second compile
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.jit(_g)(x)))

    def _bad(x):
        raise ValueError("no such channel")

    wait = jitcache.CachedFunction(_bad, name="test._bad").start(x)
    with pytest.raises(ValueError, match="no such channel"):
        wait()


def test_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("LEMSIM_JIT_CACHE", "off")
    assert jitcache.cache_dir() is None
    fn = jitcache.CachedFunction(_f)
    fn(jnp.ones(2), jnp.ones(2))
    assert fn.misses == 0 and fn.hits == 0


def test_a_damaged_entry_is_compiled_again(folder):
    jax.clear_caches()
    fn = jitcache.CachedFunction(_f)
    fn(jnp.ones(5), jnp.ones(5))
    (entry,) = folder.glob("*.jitcache")
    entry.write_bytes(entry.read_bytes()[:100])        # truncated
    jax.clear_caches()
    again = jitcache.CachedFunction(_f)
    out = again(jnp.ones(5) * 4.0, jnp.ones(5))
    assert again.hits == 0 and again.misses == 1
    np.testing.assert_array_equal(np.asarray(out[0]), np.full(5, 1.0))


def test_prefetch_loads_the_last_runs_executables_in_a_thread_and_a_stale_list_only_costs_a_load(folder):
    """remember() lists what this process read or wrote; prefetch() with the same tag starts
    those loads in the background thread, and a look-up takes the loaded executable (a hit, no
    trace) with the bits of plain jax.jit. An entry removed since is skipped; a list of another
    tag is not read."""
    jax.clear_caches()
    x, y = jnp.linspace(0.5, 3.0, 9), jnp.arange(9.0)
    jitcache._used.clear()
    jitcache.CachedFunction(_f)(x, y)                      # written
    jitcache.CachedFunction(_f)(x[:4], y[:4])              # another entry, removed below
    assert len(jitcache._used) == 2
    jitcache.remember("tag-a")
    small = folder / jitcache._used[1]
    small.unlink()
    jitcache._used.clear()
    assert jitcache.prefetch("tag-b") == 0                 # no list for another tag
    assert jitcache.prefetch("tag-a") == 1                 # the removed entry is skipped
    (name,) = jitcache._pending
    jitcache._pending[name].result(timeout=60)             # loaded in the thread
    fresh = jitcache.CachedFunction(_f)
    _traces.clear()
    got = fresh(x, y)
    assert fresh.hits == 1 and fresh.misses == 0 and not jitcache._pending
    assert not any("_f" in n for n in _traces), _traces
    expected = jax.jit(_f)(x, y)
    for a, b in zip(expected, got):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert jitcache._used == [name]


_FASTBIN_PROBE = r"""
import ctypes, os, sys
import lemsim
class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                               "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL(None)
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
libc.mallinfo2.restype = MallInfo2
blocks = [libc.malloc(40) for _ in range(200)]       # beyond the 7 a size the thread cache keeps
for b in blocks:
    libc.free(b)
print(lemsim.MALLOC_WITHOUT_FASTBINS, libc.mallinfo2().fsmblks)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_importing_lemsim_turns_glibcs_fastbins_off_unless_told_not_to():
    """Small freed blocks then go to the ordinary bins: none is held in a fastbin (mallinfo2's
    fsmblks), where with LEMSIM_MALLOC=default they are."""
    def probe(env):
        out = subprocess.run([sys.executable, "-c", _FASTBIN_PROBE], env=env, capture_output=True,
                             text=True, check=True).stdout.split()
        return out[0], int(out[1])

    base = {k: v for k, v in os.environ.items() if k != "LEMSIM_MALLOC"}
    assert probe(base) == ("True", 0)
    flag, held = probe({**base, "LEMSIM_MALLOC": "default"})
    assert flag == "False" and held >= 100 * 40


def test_the_batch_chunks_key_names_its_dispersed_leaves_in_an_order_no_hash_seed_changes():
    """A Monte Carlo process finds its batch chunk on disk by a key that includes the dispersed
    parameter paths; a frozenset lists strings in an order set by the interpreter's hash seed,
    so a key written from it would differ (and miss) in every new process."""
    paths = ["lgc.nav.site_radius_m", "imu.gyro.bias_radps", "mass.dps_propellant_kg", "terrain.seed",
             "propulsion.dps_isp_s", "landing_radar.noise_m", "imu.accel.bias_mps2", "lgc.initial_error_m"]
    code = ("from lemsim.sim import run; "
            f"print(repr(run._jitted_batch_chunk(50, frozenset({paths!r})).static))")
    keys = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env=dict(os.environ, PYTHONHASHSEED=str(seed))).stdout for seed in (1, 2, 3)}
    assert len(keys) == 1, keys
    assert sorted(paths)[0] in keys.pop()
