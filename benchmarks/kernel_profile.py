"""Where the compiled kernels spend their time, kernel by kernel, under Linux ``perf``
(docs/benchmarks.md, session 11).

    OMP_NUM_THREADS=1 python benchmarks/kernel_profile.py [seconds] [order] [work]

``work`` is ``jacobian`` (the default: the analytic Jacobian at the bench's state, as in
benchmarks/jacobian_parts.py) or ``residual``; ``seconds`` (default 10) is how long it is repeated
and recorded, ``order`` (default 3) the basis order. The script compiles the work, names the kernels
for perf, records its own process with ``perf record -p`` while it repeats the work, and prints each
compiled function's share of the samples in compiled code (the rest is the Python loop around
the calls). It needs ``perf`` on the PATH and permission to record one's own processes
(``kernel.perf_event_paranoid`` at most 2).

numba's kernels are JIT code, which perf cannot name by itself: it reads the names of JIT code from
``/tmp/perf-<pid>.map``, one ``start size name`` line per function. A kernel's callees are linked
into its code library under their own symbols, and a callee that is inlined has none (it is counted
in its caller). The map has no other source for a function's size than the distance to the next
known start (at most ``MAX_SIZE``), so code between two known functions is counted to the first.
The callees' symbols are read from the libraries' LLVM code, which only a fresh compilation has
(numba's cache keeps the machine code, and a cached library names its entry point alone), so the
script compiles the kernels into a new temporary numba cache first: one to four minutes, before the
recording starts.
"""

import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

if __name__ == "__main__":
    os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="ctr-fmu-profile-")

import numpy as np

from ctr_fmu._kernels import _jit, tangent
from ctr_fmu.model.description import load_robot
from ctr_fmu.statics.forward import forward
from ctr_fmu.statics.solve import static_model
from ctr_fmu.validation.bench import ROBOT
from ctr_fmu.validation.published import TABLE2_Q_B

F = np.array([0.5, 0.5, 0.5])
MAX_SIZE = 1 << 18  # bytes: the size given to a function with no known start after it


def symbol_name(symbol: str) -> str:
    """``module.function`` of a numba symbol ``_ZN7ctr_fmu8_kernels7tangent4name...`` (the last two
    length-prefixed names); its Python wrappers (``cpython.``, ``cfunc.``) keep a ``[wrapper]`` prefix,
    and a symbol of another form is returned as it is."""
    wrapper = symbol.startswith("cfunc.") or "_ZN7cpython" in symbol
    m = re.search(r"_ZN((?:\d+[A-Za-z_][A-Za-z0-9_]*?)+)(?=B\d|E|$)", symbol)
    if not m:
        return symbol
    parts, rest = [], m.group(1)
    while rest:
        n = re.match(r"\d+", rest)
        if not n:
            break
        k = int(n.group())
        parts.append(rest[n.end():n.end() + k])
        rest = rest[n.end() + k:]
    name = ".".join(parts[-2:])
    return f"[wrapper] {name}" if wrapper else name


def kernel_symbols() -> dict[int, str]:
    """Start address -> :func:`symbol_name` of every function defined in the code libraries of the
    kernels compiled so far in this process (module docstring): the kernels and the callees linked
    into them."""
    libraries = {id(cres.library): cres.library for _, kernel in _jit.kernel_dispatchers()
                 for cres in kernel.overloads.values()}
    out = {}
    for library in libraries.values():
        try:
            code = library.get_llvm_str()
        except Exception:  # a library loaded from numba's cache keeps no LLVM code
            continue
        for symbol in re.findall(r'^define [^@]*@"?([^"(]+)"?\(', code, re.M):
            address = library.get_pointer_to_function(symbol)
            if address:
                out[address] = symbol_name(symbol)
    return out


def perf_map_lines(symbols: dict[int, str], max_size: int = MAX_SIZE) -> list[str]:
    """perf's map lines ``start size name`` (hexadecimal, no prefix), by increasing start; each size is
    the distance to the next start, at most ``max_size``."""
    starts = sorted(symbols)
    lines = []
    for i, start in enumerate(starts):
        size = min(starts[i + 1] - start, max_size) if i + 1 < len(starts) else max_size
        lines.append(f"{start:x} {size:x} {symbols[start]}")
    return lines


def workload(work: str, order: int):
    """The call to profile, compiled and run once."""
    robot = load_robot(ROBOT).with_discretisation(basis_order=order)
    model = static_model(robot, "local", "energy", None)
    q = forward(robot, TABLE2_Q_B, F).q
    a = model.arrays
    if work == "jacobian":
        def call():
            tangent.residual_jacobian(q, F, model.spatial, model.gravity, model.variant_energy, a.ip, a.fp,
                                      model._frames, model._traj, model._jac, *model._jac_ws)
    elif work == "residual":
        def call():
            model.residual(q, F)
    else:
        raise SystemExit(f"work: 'jacobian' or 'residual', not {work!r}")
    call()
    return call


def report_shares(report: str) -> list[tuple[str, float]]:
    """``(symbol, percent of all samples)`` of the user-space lines (``[.]``) of ``perf report --stdio
    --sort sym``, in its order (by decreasing share)."""
    rows = []
    for line in report.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+\[\.\]\s+(.+?)\s*$", line)
        if m:
            rows.append((m.group(2), float(m.group(1))))
    return rows


def perf_report_shares(data: str) -> list[tuple[str, float]]:
    """:func:`report_shares` of ``perf report`` on the recording ``data``."""
    return report_shares(subprocess.run(["perf", "report", "-i", data, "--stdio", "--sort", "sym"],
                                        capture_output=True, text=True, check=True).stdout)


def main(seconds: float, order: int, work: str) -> None:
    if not _jit.JIT:
        raise SystemExit("the kernels are not compiled (CTR_FMU_NO_JIT is set): nothing for perf to name")
    if shutil.which("perf") is None:
        raise SystemExit("perf is not on the PATH (Linux: the linux-tools or linux-perf package)")
    call = workload(work, order)
    path = f"/tmp/perf-{os.getpid()}.map"
    symbols = kernel_symbols()
    with open(path, "w") as f:
        f.write("\n".join(perf_map_lines(symbols)) + "\n")
    data = os.path.join(tempfile.mkdtemp(prefix="ctr-fmu-perf-"), "perf.data")
    recorder = subprocess.Popen(["perf", "record", "-q", "-F", "4000", "-p", str(os.getpid()), "-o", data, "--",
                                 "sleep", f"{seconds:g}"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.perf_counter()
    calls = 0
    while recorder.poll() is None:
        for _ in range(20):
            call()
        calls += 20
    elapsed = time.perf_counter() - t0
    if recorder.returncode != 0:
        raise SystemExit(f"perf record failed: {recorder.stderr.read().decode().strip()}")
    names = set(symbols.values())
    shares = [(name, pct) for name, pct in perf_report_shares(data) if name in names]
    total = sum(pct for _, pct in shares)
    print(f"{work} at basis order {order}: {calls} calls in {elapsed:.1f} s ({elapsed / calls * 1e6:.1f} us each, "
          f"perf running); {total:.1f} % of the samples in compiled code")
    print(f"    {'compiled function':<48} share of compiled code")
    for name, pct in shares:
        if pct / total >= 0.001:
            print(f"    {name:<48} {100 * pct / total:5.1f} %")
    os.remove(path)


if __name__ == "__main__":
    args = sys.argv[1:]
    main(float(args[0]) if args else 10.0, int(args[1]) if len(args) > 1 else 3, args[2] if len(args) > 2 else "jacobian")
