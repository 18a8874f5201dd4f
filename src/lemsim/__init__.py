"""lemsim — the LEM Mission Simulator of Grumman's LED-440-3 *True Motion Equations*, in JAX.

Importing lemsim switches JAX to float64 (lunar-orbit positions need it) and turns on the
persistent compilation cache, so a second run does not pay the compile again.
"""

from __future__ import annotations

import os
import platform

# A vmapped batch must round exactly like the same runs one by one (DESIGN: "a batch under
# vmap must equal the same runs one by one"). Two XLA CPU behaviours break that in the last
# bit, because the batched graph is rewritten differently from the single one:
#   * the algebraic simplifier reassociates divisions and multiplications ((a/b)/c -> a/(b*c)),
#     matching patterns in one graph and not in the other;
#   * on x86 the code generator fuses multiply-adds into FMA instructions depending on fusion.
# lemsim therefore turns the simplifier off and caps the instruction set at AVX (no FMA). On the
# default scenario this costs about a third of the speed of a single run
# (benchmarks/bench_foundation.py prints both); set LEMSIM_FAST_MATH=1 to keep XLA's defaults
# when bit-equality of batches does not matter. The flags must be set before JAX starts its CPU
# backend, i.e. import lemsim before running any JAX computation.
_FLAGS = ["--xla_disable_hlo_passes=algsimp"]
if platform.machine().lower() in ("x86_64", "amd64"):
    _FLAGS.append("--xla_cpu_max_isa=AVX")
if os.environ.get("LEMSIM_FAST_MATH") != "1":
    _existing = os.environ.get("XLA_FLAGS", "")
    _add = [f for f in _FLAGS if f.split("=")[0] not in _existing]
    os.environ["XLA_FLAGS"] = " ".join([_existing, *_add]).strip()
BITWISE_BATCHES = os.environ.get("LEMSIM_FAST_MATH") != "1"


def _jaxlib_version() -> tuple:
    try:
        from importlib.metadata import version
        return tuple(int(x) for x in version("jaxlib").split(".")[:2])
    except Exception:                       # not installed as a distribution: leave XLA alone
        return (0, 0)


# XLA CPU's MLIR fusion emitters spend a quarter of a closed-loop chunk's compile on kernels of a
# few 3-vector operations each; its older elemental emitters compile the same chunk with 24 % less
# CPU (the default descent chunk: 42.7 -> 32.4 CPU s, wall 29.2 -> 27.2 s), run a frame with
# 10 % less CPU (wall +3.5 %: the new emitters split some loops over two threads) and give the
# same results bit for bit (docs/performance.md, "Compile time"). The flag is set for the jaxlib
# release measured (0.10); XLA aborts on a flag it does not know, so other releases keep the default.
if _jaxlib_version() == (0, 10) and "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()


def _malloc_without_fastbins() -> bool:
    """glibc's malloc without its fastbins (``mallopt(M_MXFAST, 0)``), unless
    ``LEMSIM_MALLOC=default``. XLA builds and frees millions of small objects when it compiles a
    chunk and when it deserialises one from the cache; with fastbins, glibc spends a fifth of a
    chunk's load consolidating and unlinking them (``perf``: ``malloc_consolidate``,
    ``unlink_chunk``). Without: a warm ``lemsim run descent`` 4.67 → 4.44 s (median of five
    alternated pairs; docs/performance.md). Numbers are unchanged: it only moves memory. A no-op
    off glibc."""
    if os.environ.get("LEMSIM_MALLOC", "") == "default" or platform.system() != "Linux":
        return False
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(1, 0))          # M_MXFAST = 1 (malloc.h); 1 = done
    except (OSError, AttributeError):            # musl or another libc: leave it
        return False


MALLOC_WITHOUT_FASTBINS = _malloc_without_fastbins()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

_cache_dir = os.environ.get(
    "LEMSIM_JAX_CACHE",
    os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "lemsim", "jax"),
)
if _cache_dir and _cache_dir.lower() != "off":
    try:
        os.makedirs(_cache_dir, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", _cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    except OSError:  # read-only home: run without the cache
        pass

__version__ = "0.1.0"
