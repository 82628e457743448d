"""One JAX CPU device per core, so ``fqjax.train`` from Python runs as fast as the CLI.

The trainer splits its learners across devices, and on a CPU that runs faster
than one device using XLA's own threading (2.6x on the 2-core machine of
``docs/speed.md``). JAX makes one CPU device unless told otherwise before its
backend starts, so ``import fqjax`` sets ``jax_num_cpu_devices`` to the number of
cores the process may use, unless the user has chosen (``JAX_NUM_CPU_DEVICES``,
``jax.config.update("jax_num_cpu_devices", n)`` or ``XLA_FLAGS=
--xla_force_host_platform_device_count=n``), or JAX has already run something
(then it is too late: ``fqjax.train`` warns once, with the line that fixes it).
Only the CPU backend is affected; on a GPU the trainer uses the GPUs.
"""
from __future__ import annotations

import os
import platform
import warnings

#: What ``configure`` did: "set", "user" (the user chose), "late" (JAX had
#: started), "absent" (no JAX) or None (not run).
STATUS = None
#: The CPU devices JAX will make, as ``configure`` saw before the backend started
#: (None: unknown).
PLANNED = None


def cores() -> int:
    """CPU cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def configure() -> str:
    """Gives JAX one CPU device per core if nobody chose and JAX has not started."""
    global STATUS, PLANNED
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" in flags:
        STATUS = "user"
        counts = [part.split("=", 1)[-1] for part in flags.split()
                  if "xla_force_host_platform_device_count=" in part]
        PLANNED = int(counts[-1]) if counts and counts[-1].isdigit() else None
        return STATUS
    try:
        import jax
        from jax._src import xla_bridge
    except ImportError:
        STATUS = "absent"
        return STATUS
    if jax.config.jax_num_cpu_devices != -1:
        STATUS = "user"
        PLANNED = jax.config.jax_num_cpu_devices if jax.config.jax_num_cpu_devices > 0 else None
    elif xla_bridge.backends_are_initialized():
        STATUS = "late"
    else:
        jax.config.update("jax_num_cpu_devices", cores())
        STATUS, PLANNED = "set", cores()
    return STATUS


_warned = False


def warn_if_one_device(devices) -> None:
    """Warns once when the trainer gets one CPU device of several cores because JAX
    started before ``import fqjax`` could give it more."""
    global _warned
    if _warned or STATUS != "late" or len(devices) != 1 or cores() < 2:
        return
    if getattr(devices[0], "platform", "") != "cpu":
        return
    _warned = True
    warnings.warn(
        f"fqjax.train runs on 1 CPU device of {cores()} cores (about 2.6x slower): JAX had "
        "already started when fqjax was imported. Import fqjax before running any JAX "
        "code, or put this line right after `import jax`: "
        f"jax.config.update('jax_num_cpu_devices', {cores()})", stacklevel=3)


def machine_facts() -> dict:
    """What a timing depends on, for a study's or a benchmark's record: the CPU's model
    name (``/proc/cpuinfo``, else ``platform.processor()``), the cores, jax and jaxlib
    versions, JAX's devices and backend, ``XLA_FLAGS`` and whether loops compile into
    one kernel (:func:`fqjax.xla_options.small_loops_active`). Starts JAX's backend."""
    import jax
    import jaxlib

    from fqjax.xla_options import small_loops_active
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "jax": jax.__version__,
            "jaxlib": jaxlib.__version__, "devices": len(jax.local_devices()),
            "device_kind": jax.local_devices()[0].device_kind,
            "platform": jax.default_backend(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
            "small_loop_kernels": small_loops_active()}
