"""Where a card's numbers came from: the binary stack and the CPU that produced them.

Bit-identical episodes depend on the exact stack. A change of 1e-12 in one sensor sample
flips which treadmill seeds fall, and such changes come from a new MuJoCo, numba or NumPy
release, and from the CPU: numba compiles for the host CPU (``llvmlite``'s host name and
its features: FMA contracts multiply-adds), NumPy picks its SIMD kernels at run time by the
CPU features it finds, and OpenBLAS (NumPy's and SciPy's BLAS) picks its kernels the same
way. So a card records what it ran on (:func:`collect`) and a re-run says what differs
(:func:`differences`).

The record names versions and CPU features only: no machine paths, no host names, no
user names, so that committed cards can be published as they are.
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any

PACKAGES = (
    "mujoco",
    "numpy",
    "numba",
    "llvmlite",
    "scipy",
    "onnxruntime",
    "onnx",
    "osqp",
    "pin",
    "gymnasium",
)
"""The distributions whose versions can change an episode (``importlib.metadata`` names)."""

CPU_FLAGS = (
    "sse4_1",
    "sse4_2",
    "fma",
    "avx",
    "avx2",
    "avx512f",
    "avx512dq",
    "avx512cd",
    "avx512bw",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "avx512_fp16",
    "amx_tile",
    "f16c",
    "bmi1",
    "bmi2",
    "asimd",
    "sve",
)
"""The CPU features that change floating-point results or the kernels chosen (x86 and
Arm names as ``/proc/cpuinfo`` spells them)."""

NOT_INSTALLED = "not installed"
UNKNOWN = "unknown"

BIT_EXACT = (
    "Episodes are bit-identical only on the same package versions (constraints/pinned.txt) "
    "and the same CPU family (the numba host CPU and the NumPy dispatch below); elsewhere a "
    "re-run agrees statistically: its per-task success rates lie within this card's intervals."
)
"""What a card promises about reproduction (``cheetah3 score --verify`` checks it)."""


def package_versions() -> dict[str, str]:
    """``{distribution: version}`` for :data:`PACKAGES`, ``"not installed"`` where absent."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = NOT_INSTALLED
    return out


def _cpuinfo() -> tuple[str, set[str]]:
    """The CPU model name and its flags from ``/proc/cpuinfo`` (first processor only)."""
    model, flags = UNKNOWN, set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip().lower()
                if key in ("model name", "cpu model", "hardware") and model == UNKNOWN:
                    model = value.strip() or UNKNOWN
                elif key in ("flags", "features") and not flags:
                    flags = set(value.split())
                if not line.strip() and flags:
                    break
    except OSError:
        pass
    if model == UNKNOWN:
        model = platform.processor() or UNKNOWN
    return model, flags


def _numba_cpu() -> dict[str, Any]:
    """The CPU numba compiles for: llvmlite's host name and features, and the override."""
    out: dict[str, Any] = {
        "host_cpu_name": UNKNOWN,
        "NUMBA_CPU_NAME": os.environ.get("NUMBA_CPU_NAME"),
        "NUMBA_CPU_FEATURES": os.environ.get("NUMBA_CPU_FEATURES"),
    }
    try:
        import llvmlite.binding as llvm

        out["host_cpu_name"] = llvm.get_host_cpu_name()
    except Exception:
        pass
    try:
        from numba.core import config

        out["NUMBA_CPU_NAME"] = config.CPU_NAME or out["NUMBA_CPU_NAME"]
        out["NUMBA_CPU_FEATURES"] = config.CPU_FEATURES or out["NUMBA_CPU_FEATURES"]
    except Exception:
        pass
    return out


def _numpy_dispatch() -> dict[str, Any]:
    """NumPy's SIMD dispatch: the features it found and uses, its baseline and targets."""
    out: dict[str, Any] = {
        "features": [],
        "baseline": [],
        "dispatch": [],
        "NPY_DISABLE_CPU_FEATURES": os.environ.get("NPY_DISABLE_CPU_FEATURES"),
    }
    umath = None
    for name in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):
        try:
            umath = __import__(name, fromlist=["__cpu_features__"])
            break
        except Exception:
            continue
    if umath is not None:
        features = getattr(umath, "__cpu_features__", {})
        out["features"] = sorted(k for k, v in features.items() if v)
        out["baseline"] = list(getattr(umath, "__cpu_baseline__", []))
        out["dispatch"] = list(getattr(umath, "__cpu_dispatch__", []))
    return out


def _openblas() -> dict[str, Any]:
    """The BLAS kernels NumPy and SciPy use: OpenBLAS picks them at run time by CPU
    (``DYNAMIC_ARCH``: Haswell kernels on an AVX2 CPU, SkylakeX ones with AVX-512), and
    ``OPENBLAS_CORETYPE`` forces one. Read from the bundled libraries' own functions."""
    import ctypes
    import glob
    import importlib.util

    out: dict[str, Any] = {"OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE")}
    for pkg in ("numpy", "scipy"):
        info = {"corename": UNKNOWN, "config": UNKNOWN}
        try:
            spec = importlib.util.find_spec(pkg)
            root = os.path.dirname(os.path.dirname(spec.origin)) if spec and spec.origin else None
            libs = sorted(glob.glob(os.path.join(root, f"{pkg}.libs", "*openblas*"))) if root else []
            if libs:
                lib = ctypes.CDLL(libs[0])
                for key, names in (
                    ("corename", ("scipy_openblas_get_corename64_", "scipy_openblas_get_corename")),
                    ("config", ("scipy_openblas_get_config64_", "scipy_openblas_get_config")),
                ):
                    fn = next((getattr(lib, n) for n in names if hasattr(lib, n)), None)
                    if fn is not None:
                        fn.restype = ctypes.c_char_p
                        info[key] = fn().decode("ascii", "replace").strip()
        except Exception:
            pass
        out[pkg] = info
    return out


def collect(protocol_hash: str | None = None) -> dict[str, Any]:
    """The provenance record of a scoring run on this machine (JSON-ready).

    ``{"python", "packages": {name: version}, "cpu": {"model", "machine", "flags",
    "numba", "numpy", "openblas"}, "platform": {"system", "release", "machine", "libc"},
    "protocol_hash", "bit_exact"}``. ``cpu.flags`` lists only the features of
    :data:`CPU_FLAGS` that the CPU has.
    """
    model, flags = _cpuinfo()
    libc = platform.libc_ver()
    return {
        "python": platform.python_version(),
        "python_implementation": sys.implementation.name,
        "packages": package_versions(),
        "cpu": {
            "model": model,
            "machine": platform.machine(),
            "flags": sorted(f for f in CPU_FLAGS if f in flags),
            "numba": _numba_cpu(),
            "numpy": _numpy_dispatch(),
            "openblas": _openblas(),
        },
        "platform": {
            "system": platform.system(),
            "release": platform.release(),
            "machine": platform.machine(),
            "libc": " ".join(x for x in libc if x) or UNKNOWN,
        },
        "protocol_hash": protocol_hash,
        "bit_exact": BIT_EXACT,
    }


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def _show(v: Any) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(map(str, v)) + "]"
    return "absent" if v is None else str(v)


# Fields that describe the record or the OS kernel, not what an episode computes.
_IGNORED = ("bit_exact", "platform.release")


def differences(a: dict, b: dict) -> list[str]:
    """One line for every version, CPU feature or setting that differs between two
    provenance records (``a`` first, e.g. the card's, then ``b``, e.g. this machine's).

    Feature lists are compared as sets and name the features gained and lost; the
    statement text and the kernel release are not compared. Equal records give ``[]``.
    """
    fa, fb = _flatten(a or {}), _flatten(b or {})
    lines = []
    for key in sorted(set(fa) | set(fb)):
        if key in _IGNORED:
            continue
        va, vb = fa.get(key), fb.get(key)
        if isinstance(va, list) or isinstance(vb, list):
            sa, sb = set(va or []), set(vb or [])
            if key.endswith(("baseline", "dispatch")) and list(va or []) != list(vb or []):
                lines.append(f"{key}: {_show(va)} -> {_show(vb)}")
            elif sa != sb:
                parts = []
                if sa - sb:
                    parts.append("only in the first: " + ", ".join(sorted(sa - sb)))
                if sb - sa:
                    parts.append("only in the second: " + ", ".join(sorted(sb - sa)))
                lines.append(f"{key}: " + "; ".join(parts))
        elif va != vb:
            lines.append(f"{key}: {_show(va)} -> {_show(vb)}")
    return lines
