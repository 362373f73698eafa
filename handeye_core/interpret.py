"""The compiled kernel's own Python source, run by the interpreter while numba compiles it.

numba compiles the kernel on its first use (about 5 s for one law from an empty cache, on the
machine of benchmarks/bench_cold_start.py). Until it is compiled, a caller may step with the
kernel's *twin*: the same Python functions numba compiles (each dispatcher's ``py_func``), with
every compiled function they reach (a name in their module's globals, or a closure cell, such as
the law dispatch chain of controllers/) swapped for its own twin, so running it compiles nothing.
It is the same source, so the same rules, in the same IEEE double arithmetic: the results agree
with the compiled kernel's bit for bit (tests/test_interpret.py checks every law, both
kinematics and every scenario, and a run switched from one to the other mid-way). It is about
40 times slower than compiled (about 20 µs a camera frame of a point-kinematics ADRC run): ample
for the live dashboard (1000 frames per simulated second), not for batches.

The kernel writes its results into the arrays it is given; a twin does the same, on the same
arrays, so a run can go on with the compiled kernel from wherever the twin left it.
"""

from __future__ import annotations

from types import CellType, CodeType, FunctionType

from .jit import Dispatcher

_PACKAGE = __name__.rpartition(".")[0]  # "handeye_core": only its own functions are twinned


def python_twin(fn: Dispatcher | FunctionType) -> FunctionType:
    """The interpreted twin of a compiled function of the core (see the module)."""
    return _Twins().of(fn)


def _names(code: CodeType) -> set[str]:
    """The global names a function's code (and the code nested in it) may look up."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, CodeType):
            names |= _names(const)
    return names


class _Twins:
    """One set of twins that call each other (built once per :func:`python_twin`)."""

    def __init__(self) -> None:
        self._done: dict[int, FunctionType] = {}  # id(original) -> its twin
        self._globals: dict[int, dict] = {}  # id(a module's globals) -> the twins' copy of them
        self._keep: list[object] = []  # the originals, so their ids stay theirs

    def of(self, obj: object) -> object:
        """The twin of a compiled function or of one of the core's Python functions; anything
        else (numpy, math, constants) is itself."""
        if isinstance(obj, Dispatcher):
            return self._twin(obj, obj.py_func)
        if isinstance(obj, FunctionType) and obj.__module__.startswith(_PACKAGE + "."):
            return self._twin(obj, obj)
        return obj

    def _twin(self, key: object, f: FunctionType) -> FunctionType:
        done = self._done.get(id(key))
        if done is not None:
            return done
        g = self._globals.get(id(f.__globals__))
        if g is None:
            g = self._globals[id(f.__globals__)] = dict(f.__globals__)
        cells = None
        if f.__closure__ is not None:
            cells = tuple(CellType(self.of(cell.cell_contents)) for cell in f.__closure__)
        twin = FunctionType(f.__code__, g, f.__name__, f.__defaults__, cells)
        twin.__kwdefaults__, twin.__doc__ = f.__kwdefaults__, f.__doc__
        twin.__qualname__ = f.__qualname__
        self._done[id(key)] = twin
        self._keep.append(key)
        for name in _names(f.__code__):  # after registering: functions may call each other
            if name in f.__globals__:
                g[name] = self.of(f.__globals__[name])
        return twin
