import lemsim  # noqa: F401  (float64 on)

import gc
import os

# lemsim.jitcache's disk cache off for the suite (each miss serialises and writes its executable);
# tests/test_jitcache.py turns it on in a folder of its own.
os.environ.setdefault("LEMSIM_JIT_CACHE", "off")

import jax
import pytest


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_code():
    """Drop JAX's in-memory executables after each test module. Every compiled XLA CPU executable
    keeps memory mappings; a whole suite in one process otherwise climbs past the kernel's
    vm.max_map_count (65,530 by default) and the next compile segfaults. Recompiles hit the
    persistent disk cache."""
    yield
    jax.clear_caches()
    gc.collect()


_COMPILE_LOG = os.environ.get("LEMSIM_COMPILE_LOG")
_current_test = ["(collection)"]

if _COMPILE_LOG:
    # LEMSIM_COMPILE_LOG=FILE: one line per XLA compile (or persistent-cache hit) with the test
    # that caused it, for finding what the suite compiles more than once.
    from jax import monitoring

    def _log_duration(event: str, duration: float, **kwargs) -> None:
        if event.endswith("backend_compile_duration") or event.endswith("cache_retrieval_time_sec"):
            with open(_COMPILE_LOG, "a") as f:
                f.write(f"{_current_test[0]}\t{event.rsplit('/', 1)[-1]}\t{kwargs.get('fun_name', '')}\t"
                        f"{duration:.2f}\n")

    monitoring.register_event_duration_secs_listener(_log_duration)


#: the modules that take longest (compiles of whole closed loops, batches, the station), measured
#: with ``--durations``: run first, so that under pytest-xdist (``make test``) no long module
#: starts last while the other workers have finished
_LONG_FIRST = ("test_run_outputs.py", "test_ascent_closed_loop.py", "test_rendezvous_closed_loop.py",
               "test_mission.py", "test_montecarlo.py", "test_executive.py", "test_station_lgc.py",
               "test_station_api.py", "test_descent_closed_loop.py", "test_snapshot.py",
               "test_ascent_prelaunch.py", "test_malfunction_schedules.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(_LONG_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))     # stable: module order kept


def pytest_runtest_setup(item):
    _current_test[0] = item.nodeid
