"""The machine a figure comes from: CPU model and clock, vector extension, cores and Numba threads.
Machines that look alike differ in speed (see docs/speed_notes.md), so every figure is printed with
its machine."""
import contextlib
import os
import platform

import numba
from llvmlite import binding


def _cpu_model():
    """The CPU's model name (/proc/cpuinfo) and its clock in MHz (None where not given)."""
    model, mhz = platform.processor() or platform.machine(), None
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                key, _, value = line.partition(":")
                key, value = key.strip(), value.strip()
                if key == "model name" and value:
                    model = value
                elif key == "cpu MHz" and mhz is None:
                    mhz = round(float(value))
                if key == "" and model and mhz is not None:  # the first processor's block ends
                    break
    except (OSError, ValueError):
        pass
    return model, mhz


def describe():
    """{cpu: model name, llvm_cpu: what Numba compiles for (e.g. znver1, skylake-avx512), vector:
    the widest SIMD it may use, mhz, cores, numba_threads, load_average (1 min)}."""
    model, mhz = _cpu_model()
    features = binding.get_host_cpu_features()
    vector = next((name for name in ("avx512f", "avx2", "avx", "sse4.2") if features.get(name)), "")
    return {"cpu": model, "llvm_cpu": binding.get_host_cpu_name(), "vector": vector, "mhz": mhz,
            "cores": os.cpu_count(), "numba_threads": numba.get_num_threads(),
            "load_average": round(os.getloadavg()[0], 2)}


def summary(machine=None):
    """One line of `describe()`, e.g. 'AMD EPYC (znver1, avx2, 1996 MHz), 2 cores, 2 Numba threads,
    load 1.09'."""
    m = machine or describe()
    clock = f", {m['mhz']} MHz" if m["mhz"] else ""
    return (f"{m['cpu']} ({m['llvm_cpu']}, {m['vector'] or 'no AVX'}{clock}), {m['cores']} cores, "
            f"{m['numba_threads']} Numba threads, load {m['load_average']}")


def thread_count_problem(counts):
    """Why the Numba thread counts `counts` (None: the default) cannot be used, or ''."""
    most = numba.config.NUMBA_NUM_THREADS
    bad = [count for count in counts if count is not None and not 1 <= count <= most]
    if bad:
        return (f"{bad[0]} threads: allowed 1 to {most} (the cores Numba was started with; "
                f"NUMBA_NUM_THREADS raises the limit)")
    return ""


@contextlib.contextmanager
def numba_threads(count):
    """Run the block's kernels on `count` Numba threads (None: as they are), then restore."""
    if count is None:
        yield
        return
    before = numba.get_num_threads()
    numba.set_num_threads(count)
    try:
        yield
    finally:
        numba.set_num_threads(before)
