"""Compiled executables kept on disk under a key computed without tracing.

JAX's persistent compilation cache (switched on in ``lemsim/__init__.py``) keys an executable
by the hash of the lowered module, so a warm process still traces and lowers every jitted
function before the cache can answer: for the default run's chunk that is most of the warm
start-up (benchmarks/bench_startup.py). :func:`jit` keys the compiled executable instead by
what determines the trace:

* the fingerprint of lemsim's code (every file of the installed package, so editing any of them
  misses), the versions of Python, jax, jaxlib and numpy, ``XLA_FLAGS``, JAX's configuration
  and the backend's platform and devices;
* the function's name and any static ``key`` its caller gives (a closure's captured values);
* the arguments' tree structure (static fields included) and every leaf's shape, dtype and
  weak type.

A hit deserialises the executable (``jax.experimental.serialize_executable``) and runs it: no
trace, no lowering. A miss traces, lowers and compiles as ``jax.jit`` does (the persistent cache
may still save the compile), then writes the executable. The executable is the same one that
``jax.jit`` would run, so the results are bit for bit the same. Functions must be pure and read
no state outside lemsim's files and their arguments (true of lemsim's jitted functions).

The cache lives in ``<lemsim cache>/jit`` beside JAX's (``LEMSIM_JAX_CACHE``), or in the folder
``LEMSIM_JIT_CACHE`` names; ``LEMSIM_JIT_CACHE=off`` (or the JAX cache off) makes :func:`jit` plain
``jax.jit``. The newest ``MAX_ENTRIES`` files are kept. The test suite runs with it off
(tests/conftest.py): a miss costs a serialisation and a write, and the suite compiles hundreds of
distinct executables; tests/test_jitcache.py turns it on.

Deserialising a large executable takes seconds (the closed loop's chunk: ≈ 2.5 s) but releases
the GIL. :func:`prefetch` starts loading, in a background thread, the executables that the last
process with the same *tag* (a command line, say) used, the largest first, while the process
imports, loads and builds; :func:`remember` writes that list at the end of a run. A look-up
takes a prefetched executable if its load has started, and otherwise reads the file itself. The
list only orders work: every executable is still found by its key, so a stale list costs a wasted
load, never a wrong result.
"""

from __future__ import annotations

import concurrent.futures
import functools
import hashlib
import io
import os
import pickle
import platform
import sys
import tempfile
import threading
import zlib
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np

#: files kept in the cache folder (the oldest are removed when a new one is written)
MAX_ENTRIES = 64

_FORMAT = b"lemsim-jitcache-1\n"


def cache_dir() -> Path | None:
    """The folder of the executables (``LEMSIM_JIT_CACHE`` if it names one, else ``jit`` beside
    JAX's cache), or None when the disk cache is off."""
    setting = os.environ.get("LEMSIM_JIT_CACHE", "")
    if setting.lower() == "off":
        return None
    if setting:
        return Path(setting)
    base = jax.config.jax_compilation_cache_dir
    if not base:
        return None
    return Path(base).parent / "jit"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """What every key shares: lemsim's files, the versions, XLA_FLAGS, JAX's configuration."""
    import jaxlib

    h = hashlib.sha256()
    root = Path(__file__).resolve().parent
    for p in sorted(root.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(root)).encode())
            h.update(b"\0")
            h.update(p.read_bytes())
            h.update(b"\0")
    config = sorted((k, repr(v)) for k, v in jax.config.values.items() if "cache" not in k and "log" not in k)
    h.update(repr((sys.version, platform.machine(), jax.__version__, jaxlib.__version__, np.__version__,
                   os.environ.get("XLA_FLAGS", ""), config)).encode())
    return h.hexdigest()


def _backend_key() -> str:
    devices = jax.devices()
    return repr([(d.platform, d.device_kind, d.id) for d in devices])


def _leaf_key(x) -> str:
    t = jax.typeof(x)
    return f"{t.dtype}{list(t.shape)}{'w' if getattr(t, 'weak_type', False) else ''}"


def call_key(name: str, static: Any, args) -> tuple[str, jax.tree_util.PyTreeDef]:
    """(hex key, input tree) of a call of ``name`` (static part ``static``) on ``args`` (a
    pytree: ``(positional, keyword)``)."""
    leaves, tree = jax.tree_util.tree_flatten(args)
    h = hashlib.sha256()
    h.update(repr((code_fingerprint(), _backend_key(), name, static, str(tree))).encode())
    h.update(",".join(_leaf_key(x) for x in leaves).encode())
    return h.hexdigest(), tree


_used: list[str] = []              # cache files this process read or wrote, in the order it did
_pending: dict[str, concurrent.futures.Future] = {}   # file name -> its load in the prefetch thread


def _list_path(tag: str) -> Path | None:
    folder = cache_dir()
    if folder is None:
        return None
    h = hashlib.sha256(repr((code_fingerprint(), tag)).encode()).hexdigest()
    return folder / f"{h}.prefetch"


def prefetch(tag: str) -> int:
    """Start loading, in one background thread, the executables that the last process which
    called :func:`remember` with this ``tag`` (and the same code) used; returns how many. A no-op
    when the cache is off or no list exists."""
    path = _list_path(tag)
    if path is None or not path.is_file():
        return 0
    try:
        names = [n for n in path.read_text().split() if n.endswith(".jitcache") and "/" not in n]
    except OSError:
        return 0
    folder = path.parent
    sizes = {}
    for name in names:
        try:
            sizes[name] = (folder / name).stat().st_size
        except OSError:
            pass
    # largest first: the process reads what the thread has not started itself, so the small
    # executables it needs early do not wait behind the chunk's seconds-long load
    names = sorted(sizes, key=sizes.get, reverse=True)
    jobs = []
    for name in names:
        if name not in _pending:
            _pending[name] = concurrent.futures.Future()
            jobs.append((folder / name, _pending[name]))
    if jobs:
        # a daemon thread: a process that ends early (a refused argument) does not wait for it
        threading.Thread(target=_prefetch_worker, args=(jobs,), daemon=True, name="lemsim-prefetch").start()
    return len(jobs)


def _prefetch_worker(jobs) -> None:
    for path, fut in jobs:
        if not fut.set_running_or_notify_cancel():
            continue                         # the process read it itself
        try:
            fut.set_result(_read(path))
        except BaseException as exc:  # noqa: BLE001 - handed to the look-up, which compiles instead
            fut.set_exception(exc)


def remember(tag: str) -> None:
    """Write the executables this process used (read or written), for :func:`prefetch`."""
    path = _list_path(tag)
    if path is None or not _used:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp") as f:
            f.write("\n".join(dict.fromkeys(_used)) + "\n")
        os.replace(f.name, path)
        lists = sorted(path.parent.glob("*.prefetch"), key=lambda p: p.stat().st_mtime)
        for old in lists[:-MAX_ENTRIES]:
            old.unlink(missing_ok=True)
    except OSError:
        pass


def _load(path: Path):
    """The executable in ``path``: the prefetch thread's if its load has started, else read now."""
    fut = _pending.pop(path.name, None)
    if fut is not None and not fut.cancel():
        return fut.result()
    return _read(path)


def _read(path: Path):
    from jax.experimental import serialize_executable

    data = path.read_bytes()
    if not data.startswith(_FORMAT):
        return None
    payload, in_tree, out_tree = pickle.loads(zlib.decompress(data[len(_FORMAT):]))
    return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)


class _CapturedBytes:
    """While active, remembers the serialised executables that JAX's persistent cache hands
    out. An executable loaded from that cache does not serialise again completely (XLA CPU:
    "Function wrapped_sqrt not found" when the copy is loaded), so :func:`_write` stores the
    cache's own bytes for it, which are those of the freshly compiled executable."""

    def __init__(self):
        self.found: list[tuple[Any, bytes]] = []

    def __enter__(self):
        try:
            from jax._src import compilation_cache as cc
        except ImportError:
            return self
        orig = cc.get_executable_and_time

        def capture(cache_key, compile_options, backend, executable_devices):
            cache = cc._get_cache(backend)
            raw = None if cache is None else cache.get(cache_key)
            if raw is None:
                return orig(cache_key, compile_options, backend, executable_devices)
            serialized, compile_time = cc.extract_executable_and_time(cc.decompress_executable(raw))
            exe = backend.deserialize_executable(serialized, executable_devices, compile_options)
            self.found.append((exe, serialized))
            return exe, compile_time

        self._cc, self._orig = cc, orig
        cc.get_executable_and_time = capture
        return self

    def __exit__(self, *exc):
        if getattr(self, "_cc", None) is not None:
            self._cc.get_executable_and_time = self._orig
        return False


_compiles = [0]                   # backend compiles and persistent-cache reads seen so far


def _count_compiles(event: str, duration: float, **kwargs) -> None:
    if event.endswith("backend_compile_duration"):
        _compiles[0] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compiles)


def _write(path: Path, compiled, captured: list[tuple[Any, bytes]]) -> bool:
    """Write the executable to ``path``; True if it was written."""
    from jax.experimental import serialize_executable

    class Pickler(serialize_executable._JaxPjrtPickler):
        def persistent_id(self, obj):
            for exe, serialized in captured:
                if obj is exe:
                    return ("exec", serialized)
            return super().persistent_id(obj)

    try:
        if compiled._params.const_args:
            return False                     # constants outside the executable: not serialisable
        unloaded = compiled._executable._unloaded_executable
        args_info_flat, in_tree = jax.tree_util.tree_flatten(compiled.args_info)
        with io.BytesIO() as f:
            Pickler(f).dump((unloaded, args_info_flat, compiled._no_kwargs))
            payload = f.getvalue()
        data = _FORMAT + zlib.compress(pickle.dumps((payload, in_tree, compiled.out_tree)), 1)
    except Exception:  # noqa: BLE001 - an executable that cannot be serialised stays in memory only
        return False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False, suffix=".tmp") as f:
            f.write(data)
        os.replace(f.name, path)
        entries = sorted(path.parent.glob("*.jitcache"), key=lambda p: p.stat().st_mtime)
        for old in entries[:-MAX_ENTRIES]:
            old.unlink(missing_ok=True)
    except OSError:  # read-only or full disk: the run goes on without it
        return False
    return True


class CachedFunction:
    """``jax.jit(fn)`` whose compiled executables are looked up by :func:`call_key` first in
    memory, then on disk, before anything is traced. Called under a trace (inside another
    jit, vmap, grad) or with the disk cache off it is ``jax.jit(fn)``; other attributes
    (``lower``, ``trace``, ``eval_shape``) are ``jax.jit(fn)``'s. ``hits``/``misses`` count disk
    look-ups."""

    def __init__(self, fn: Callable, name: str | None = None, static: Any = None):
        self.fn = fn
        self.jitted = jax.jit(fn)
        self.name = name or f"{fn.__module__}.{fn.__qualname__}"
        self.static = static
        self._memory: dict = {}
        self._last = None                # (input tree, executable) of the previous call
        self._from_disk: set = set()     # loaded, not yet run once
        self._skip_disk = False          # an entry failed to run: compile from now on
        self.hits = self.misses = 0
        functools.update_wrapper(self, fn)

    def __getattr__(self, attr):
        return getattr(self.jitted, attr)

    def compiled(self, *args, **kwargs):
        """The compiled executable for ``args`` (from memory, disk, or compiled now)."""
        leaves, tree = jax.tree_util.tree_flatten((args, kwargs))
        types = tuple(map(jax.typeof, leaves))
        found = self._memory.get((tree, types))
        if found is not None:
            return found
        key, _ = call_key(self.name, self.static, (args, kwargs))
        folder = cache_dir()
        path = None if folder is None else folder / f"{key}.jitcache"
        if path is not None and path.is_file() and not self._skip_disk:
            try:
                found = _load(path)
            except Exception:  # noqa: BLE001 - a damaged or foreign entry: compile again
                found = None
            if found is not None:
                self.hits += 1
                self._from_disk.add(found)
                _used.append(path.name)
        if found is None:
            before = _compiles[0]
            with _CapturedBytes() as captured:
                found = self.jitted.lower(*args, **kwargs).compile()
            if path is not None:
                self.misses += 1
                # An executable JAX had in memory already may have come from its persistent
                # cache earlier in the process (its bytes not captured): not written, since its
                # copy would not load. It is written by the next process that needs it.
                if _compiles[0] > before and _write(path, found, captured.found):
                    _used.append(path.name)
        self._memory[(tree, types)] = found
        return found

    def start(self, *args, **kwargs) -> Callable[[], None]:
        """Begin :meth:`compiled` for these arguments in a background thread; returns a function
        that waits for it (and raises what it raised). A cold process traces, lowers and
        compiles a run's chunk (XLA's compile releases the GIL) while the main thread makes the
        t = 0 record and compiles that; a warm one loads it. Call the waiter before calling the
        function with these arguments, or both would compile. With the disk cache off, calls
        are plain ``jax.jit`` (``__call__``), whose cache this would not fill: a no-op then."""
        if cache_dir() is None:
            return lambda: None
        fut: concurrent.futures.Future = concurrent.futures.Future()

        def work():
            if not fut.set_running_or_notify_cancel():
                return
            try:
                self.compiled(*args, **kwargs)
                fut.set_result(None)
            except BaseException as exc:  # noqa: BLE001 - raised by the waiter in the caller's thread
                fut.set_exception(exc)

        # not a daemon: the interpreter waits for it at exit, since a process that exits while
        # XLA compiles in another thread aborts (SIGABRT, "exception not rethrown"), e.g. a run
        # that ends at its t = 0 record
        threading.Thread(target=work, daemon=False, name=f"lemsim-compile {self.name}").start()
        return fut.result

    def __call__(self, *args, **kwargs):
        leaves, tree = jax.tree_util.tree_flatten((args, kwargs))
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self.jitted(*args, **kwargs)
        last = self._last
        if last is not None and last[0] == tree:
            # the executable of the previous call: it checks every argument's shape and dtype
            # itself (TypeError on a mismatch; weak types change only the trace, not the
            # executable), which is much cheaper than a look-up per call (the station calls a
            # one-frame chunk 20 times a second)
            try:
                return last[1](*args, **kwargs)
            except TypeError:
                pass
        if cache_dir() is None:
            return self.jitted(*args, **kwargs)
        found = self.compiled(*args, **kwargs)
        if found in self._from_disk:
            self._from_disk.discard(found)
            try:
                out = found(*args, **kwargs)
                jax.block_until_ready(out)
            except Exception:  # noqa: BLE001 - an entry that loads but does not run: compile again
                self._drop(*args, **kwargs)
                found = self.compiled(*args, **kwargs)
                out = found(*args, **kwargs)
            self._last = (tree, found)
            return out
        self._last = (tree, found)
        return found(*args, **kwargs)

    def _drop(self, *args, **kwargs):
        """Forget the executable for these arguments, in memory and on disk."""
        leaves, tree = jax.tree_util.tree_flatten((args, kwargs))
        self._memory.pop((tree, tuple(map(jax.typeof, leaves))), None)
        key, _ = call_key(self.name, self.static, (args, kwargs))
        folder = cache_dir()
        if folder is not None:
            (folder / f"{key}.jitcache").unlink(missing_ok=True)
        self._skip_disk = True


def jit(fn: Callable | None = None, *, name: str | None = None, static: Any = None):
    """``jax.jit`` with the executables cached by :func:`call_key` (array arguments only: no
    static arguments).
    ``static`` names what the function's closure captured (it is part of the key)."""
    if fn is None:
        return lambda f: CachedFunction(f, name, static)
    return CachedFunction(fn, name, static)
