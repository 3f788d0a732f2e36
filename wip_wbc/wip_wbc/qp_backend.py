"""proxsuite, loaded in its portable build: the same QP gives the same bits in every process.

proxsuite 0.8's package ``__init__`` loads its AVX-512 or AVX2 build when the CPU has the
instructions.  Measured on this machine, those builds return, for one and the same dense QP
(the weighted QP of [8], 17 variables), one of two solutions differing in the last bits
(1.6e-12 N m in the torques at tick 0) depending on the alignment of the buffers the heap gives
them: a 64-byte-aligned ``malloc`` makes every process agree, and the portable build gives one
solution always.  Lockstep runs must be reproducible bit for bit across processes (the tests
compare DDS runs payload by payload); in a run where the robot falls that 1e-12 grew to 0.09 N m
within 50 ticks.  The portable build is as fast at these sizes (9.4 vs 10.0 us warm solve).

So this module makes proxsuite's CPU probe report no AVX before the first import of proxsuite.
``WIP_PROXSUITE_SIMD=1`` keeps proxsuite's own choice.  When proxsuite was already imported
(by the host program, before ``wip_wbc``) with a SIMD build, a ``RuntimeWarning`` says that
runs are not reproducible across processes, and :data:`PORTABLE_BUILD` is False.
"""

from __future__ import annotations

import os
import sys
import types
import warnings

SIMD_ENV = "WIP_PROXSUITE_SIMD"
"""Set to ``1`` to let proxsuite load its AVX-512 / AVX2 build (not reproducible, see above)."""
PORTABLE_MODULE = "proxsuite.proxsuite_pywrap"
"""proxsuite's build without explicit vectorisation."""
_PROBE = "proxsuite.instructionset"


def _import() -> types.ModuleType:
    if os.environ.get(SIMD_ENV) == "1" or "proxsuite" in sys.modules:
        import proxsuite

        return proxsuite
    probe = types.ModuleType(_PROBE)
    probe.has_AVX512F = probe.has_AVX2 = lambda: False  # type: ignore[attr-defined]
    sys.modules[_PROBE] = probe
    try:
        import proxsuite
    finally:
        del sys.modules[_PROBE]
        if sys.modules.get("proxsuite") is not None:
            vars(sys.modules["proxsuite"]).pop("instructionset", None)
    return proxsuite


proxsuite = _import()
PORTABLE_BUILD: bool = proxsuite._submodule.__name__ == PORTABLE_MODULE
"""True when the loaded build is the portable one."""
if not PORTABLE_BUILD and os.environ.get(SIMD_ENV) != "1":
    warnings.warn(
        f"proxsuite was imported before wip_wbc and loaded {proxsuite._submodule.__name__}: "
        "QP solutions (and lockstep runs) may differ between processes in the last bits; "
        "import wip_wbc first",
        RuntimeWarning,
        stacklevel=2,
    )
