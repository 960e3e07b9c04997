"""Which CPU this is, what it computes natively, and the precision the trainer picks from it.

The SAC update's speed depends on the CPU more than on anything else here: the same update ran
at ~150-200 float32 updates/s on an Intel CPU with AMX and at 45 on a 2-core AMD EPYC with AVX2
only, and its bfloat16 hidden layers ran 1.5x faster than float32 with AMX but 9x slower without
native bfloat16 (emulated; ``docs/RESULTS.md``). So the trainer picks its precision from the CPU
(:func:`choose_precision`, a pure function of the flags), and every benchmark prints
:func:`describe` next to its figures.

Ground floor: the standard library only (torch is consulted only when it is already imported).
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

__all__ = ["PRECISIONS", "CpuInfo", "PrecisionChoice", "choose_precision", "cpu_info",
           "describe", "native_bf16", "onednn_isa_cap", "parse_cpuinfo", "summary"]

PRECISIONS = ("auto", "bf16", "float32")
"""What a config may ask for: ``auto`` (by capability), or one of the two forced."""

ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
"""The x86 flags (``/proc/cpuinfo`` names) that decide how fast the update runs."""

_EMULATED_BF16_SLOWDOWN = ("about 9x slower than float32 (bf16 4.8 vs float32 45.3 updates/s on "
                           "an AVX2-only AMD EPYC)")

# oneDNN's ISA names (ONEDNN_MAX_CPU_ISA, docs "CPU dispatcher control") in the order each level
# includes the ones before it, up to the two that compute bfloat16 natively.
_ONEDNN_ORDER = ("SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE",
                 "AVX512_CORE_VNNI", "AVX512_CORE_BF16", "AVX512_CORE_FP16", "AVX10_1_512",
                 "AVX512_CORE_AMX", "AVX10_1_512_AMX", "AVX512_CORE_AMX_FP16",
                 "AVX10_1_512_AMX_FP16", "AVX10_2_512", "AVX10_2_512_AMX_2")
_ONEDNN_UNCAPPED = ("ALL", "DEFAULT")


@dataclass(frozen=True)
class CpuInfo:
    """What the trainer and the benchmarks need to know about the CPU."""

    model: str
    """Model name (``/proc/cpuinfo`` ``model name``; ``platform.processor()`` elsewhere)."""
    vendor: str
    """``GenuineIntel``, ``AuthenticAMD``, ...; empty when not known."""
    machine: str
    """``platform.machine()``: ``x86_64``, ``aarch64``, ..."""
    flags: frozenset[str]
    """The CPU's feature flags (x86 ``flags``, arm ``Features``); empty when not known."""

    def isa(self) -> dict[str, bool]:
        """Each of :data:`ISA_FLAGS`: present or not."""
        return {name: name in self.flags for name in ISA_FLAGS}


@dataclass(frozen=True)
class PrecisionChoice:
    """The precision of the update's hidden layers, and why."""

    requested: str
    """What the config asked for (one of :data:`PRECISIONS`)."""
    precision: str
    """What the update computes in: ``bf16`` or ``float32``."""
    reason: str
    """One line: why this precision on this machine."""
    warning: str | None = None
    """One line when the choice is slow here (bf16 forced without native support)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def parse_cpuinfo(text: str, machine: str = "") -> CpuInfo:
    """The first processor's model, vendor and flags from the text of ``/proc/cpuinfo``."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:  # the first processor's block is enough
                break
            continue
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip().lower(), value.strip())
    model = fields.get("model name") or fields.get("hardware") or fields.get("cpu model", "")
    flags = fields.get("flags") or fields.get("features", "")
    return CpuInfo(model=model, vendor=fields.get("vendor_id", ""), machine=machine,
                   flags=frozenset(flags.split()))


def cpu_info(cpuinfo_path: str | Path = "/proc/cpuinfo") -> CpuInfo:
    """This machine's CPU (model and flags unknown where there is no ``/proc/cpuinfo``)."""
    machine = platform.machine()
    try:
        text = Path(cpuinfo_path).read_text(errors="replace")
    except OSError:
        return CpuInfo(model=platform.processor(), vendor="", machine=machine,
                       flags=frozenset())
    info = parse_cpuinfo(text, machine)
    if not info.model:
        info = CpuInfo(platform.processor(), info.vendor, machine, info.flags)
    return info


def onednn_isa_cap(environ: Mapping[str, str] | None = None) -> str | None:
    """The cap set on oneDNN's instruction set (``ONEDNN_MAX_CPU_ISA``, or the older
    ``DNNL_MAX_CPU_ISA``), upper case; None when not set."""
    environ = os.environ if environ is None else environ
    value = environ.get("ONEDNN_MAX_CPU_ISA") or environ.get("DNNL_MAX_CPU_ISA")
    return value.strip().upper() if value and value.strip() else None


def _cap_allows(cap: str | None, level: str) -> bool:
    if cap is None or cap in _ONEDNN_UNCAPPED:
        return True
    if cap not in _ONEDNN_ORDER:
        return False  # a name we do not know: do not count on what it allows
    return _ONEDNN_ORDER.index(cap) >= _ONEDNN_ORDER.index(level)


def native_bf16(flags: Iterable[str], onednn_cap: str | None = None) -> str | None:
    """What computes bfloat16 matmuls natively on a CPU with these flags: ``AMX`` (``amx_bf16``),
    ``AVX512_BF16`` (``avx512_bf16``), or None; a oneDNN ISA cap below it takes it away."""
    flags = set(flags)
    if "amx_bf16" in flags and _cap_allows(onednn_cap, "AVX512_CORE_AMX"):
        return "AMX"
    if "avx512_bf16" in flags and _cap_allows(onednn_cap, "AVX512_CORE_BF16"):
        return "AVX512_BF16"
    return None


def choose_precision(requested: str, device: str, flags: Iterable[str],
                     onednn_cap: str | None = None) -> PrecisionChoice:
    """The update's precision for ``requested`` (``auto``, ``bf16``, ``float32``) on ``device``
    (``cpu`` or ``cuda``) with these CPU flags and oneDNN cap (pure: no machine is read).

    ``auto`` is bf16 only on a CPU that computes it natively, and of those only with AMX (no
    oneDNN cap below it), where it was measured 1.5x float32; float32 everywhere else: with
    AVX512_BF16 alone (native, but not measured faster than float32 for these small matmuls),
    without native bfloat16, and on CUDA, so that no default is slower than float32. A forced
    ``bf16`` on a CPU without native support is honoured with a warning.

    Raises:
        ValueError: ``requested`` or ``device`` is not one of the known values.
    """
    if requested not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {requested!r}")
    if device not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda', got {device!r}")
    if requested == "float32":
        return PrecisionChoice(requested, "float32", "float32 as the config asks")
    if device == "cuda":
        if requested == "bf16":
            return PrecisionChoice(requested, "bf16", "bf16 on CUDA as the config asks")
        return PrecisionChoice(requested, "float32", "float32 on CUDA (auto picks bf16 only on "
                                                     "a CPU that computes it natively)")
    flags = set(flags)
    native = native_bf16(flags, onednn_cap)
    if native == "AMX" or (native is not None and requested == "bf16"):
        how = "as the config asks" if requested == "bf16" else "auto"
        return PrecisionChoice(requested, "bf16",
                               f"bf16 ({how}): this CPU computes bfloat16 natively ({native})")
    if native is not None:
        return PrecisionChoice(requested, "float32",
                               f"float32 (auto): this CPU computes bfloat16 natively with "
                               f"{native} but not with AMX, the only one where bf16 was measured "
                               f"faster than float32 (precision = \"bf16\" to try it)")
    if "amx_bf16" in flags or "avx512_bf16" in flags:
        why = f"oneDNN is capped to {onednn_cap} (ONEDNN_MAX_CPU_ISA), below its bfloat16 ISA"
    else:
        why = "this CPU has no native bfloat16 (no AMX, no AVX512_BF16)"
    if requested == "auto":
        return PrecisionChoice(requested, "float32", f"float32 (auto): {why}")
    return PrecisionChoice(requested, "bf16", f"bf16 as the config asks, emulated: {why}",
                           warning=f"precision bf16 was asked for but {why}: the update will be "
                                   f"{_EMULATED_BF16_SLOWDOWN}; use precision = \"auto\" or "
                                   f"\"float32\"")


def describe(info: CpuInfo | None = None, onednn_cap: str | None = None,
             precision: PrecisionChoice | None = None) -> str:
    """One line for a benchmark's output: the CPU model, its ISA extensions, any oneDNN cap,
    torch's kernel level when torch is loaded, and the precision the trainer would pick here."""
    info = cpu_info() if info is None else info
    onednn_cap = onednn_isa_cap() if onednn_cap is None else onednn_cap
    present = [name for name, ok in info.isa().items() if ok]
    vendor = f" ({info.vendor})" if info.vendor else ""
    parts = [f"CPU: {info.model or 'unknown model'}{vendor}, {info.machine or '?'}, "
             f"{os.cpu_count()} cores",
             f"ISA: {' '.join(present) if present else 'none of ' + ' '.join(ISA_FLAGS)}",
             f"oneDNN ISA cap: {onednn_cap or 'none'}"]
    torch = sys.modules.get("torch")
    if torch is not None:
        parts.append(f"torch kernels: {torch.backends.cpu.get_cpu_capability()}")
    if precision is None:
        precision = choose_precision("auto", "cpu", info.flags, onednn_cap)
    parts.append(f"trainer precision: {precision.reason}")
    return "; ".join(parts)


def summary(info: CpuInfo | None = None, onednn_cap: str | None = None) -> dict[str, Any]:
    """The same as a mapping (for a run's saved config and a policy's metadata)."""
    info = cpu_info() if info is None else info
    onednn_cap = onednn_isa_cap() if onednn_cap is None else onednn_cap
    return {"model": info.model, "vendor": info.vendor, "machine": info.machine,
            "isa": [name for name, ok in info.isa().items() if ok],
            "onednn_isa_cap": onednn_cap}
