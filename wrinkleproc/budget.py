"""Stage time budgets: run a stage in a child process and stop it when its budget is spent.

pymeshlab, manifold3d and embree run C++ code that Python cannot interrupt (a signal
handler only runs once the call returns), so a time limit that really stops a stage needs
a second process.  :meth:`Budget.run` forks a child (the ``fork`` start method: the child
inherits the loaded modules and the input arrays, nothing is pickled on the way in), runs
the stage function there, and receives its result (or its exception) through a pipe.  At
the deadline the child is killed (SIGKILL) and :class:`OverBudget` — a refusal the
operator can act on, status ``rejected`` — is raised instead.  The child also dies with
its parent (``PR_SET_PDEATHSIG``), so a killed nightly job leaves nothing running.

One mechanism for every stage: the pipeline runs repair, carving and inspection through
it (``budgets`` in config/config.yaml).  The overhead is the fork and sending the result
back (pickled): measured in benchmarks/bench_fuzz.py ``--overhead`` and docs/printing.md.

Exceptions in the child come back as they were raised: wrinkleproc's own errors
(``MeshRejected``, ``InputError``, ...) with their problems, anything else re-raised as
the same type when it pickles, else as :class:`StageCrashed` carrying the child's
traceback text.  A child that dies without answering (segfault, out of memory) raises
:class:`StageCrashed`.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import pickle
import signal
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

from wrinkleproc.config import section
from wrinkleproc.errors import Problem, WrinkleprocError



class OverBudget(WrinkleprocError):
    """A stage did not finish within its time budget (status ``rejected``)."""

    status = "rejected"


class StageCrashed(RuntimeError):
    """The stage's child process died or raised an exception that could not be sent back.
    ``child_traceback`` holds the child's traceback text when there was one."""

    def __init__(self, message: str, child_traceback: str = ""):
        super().__init__(message)
        self.child_traceback = child_traceback


def budget_seconds(stage: str, triangles: int, config: dict | None = None) -> float | None:
    """The budget of ``stage`` for a mesh of ``triangles`` triangles: ``budgets.<stage>_s``
    for up to ``budgets.per_triangles`` triangles, proportionally more above (config/config.yaml:
    several times each stage's time on a 1M-triangle head on a loaded 2-core machine).
    None (no limit) when the configured value is 0 or null."""
    b = section(config, "budgets")
    base = b.get(f"{stage}_s")
    if not base:
        return None
    return float(base) * max(1.0, float(triangles) / float(b["per_triangles"]))


#: a child started by :func:`alongside` has no deadline of its own (a week): the stage it serves has one,
#: and a child dies with its parent (PR_SET_PDEATHSIG)
_ALONGSIDE_S = 7 * 24 * 3600.0


def alongside(stage: str, customer: str, file: str, fn: Callable[..., Any], *args, **kwargs) -> "Running":
    """``fn(*args, **kwargs)`` in a forked child while this process does other work that holds
    the GIL (manifold3d's constructor does): :class:`Running`, its result by ``result()``.
    For work inside a stage that already runs within its budget."""
    return Budget(stage, _ALONGSIDE_S, customer, file).start(fn, *args, **kwargs)


@dataclass
class Budget:
    """Run a stage function within ``seconds`` (None: in this process, no limit).

    ``stage``, ``customer`` and ``file`` name the refusal: *"the repair stage did not
    finish within its 90 s budget ..."*.
    """

    stage: str
    seconds: float | None
    customer: str = ""
    file: str = ""
    fix: str = ("the scan may be broken in a way this stage cannot handle: rescan, or export a simpler "
                "(decimated, at most 1M triangles) model; the budget is `budgets` in config/config.yaml.")

    def run(self, fn: Callable[..., Any], *args, **kwargs) -> Any:
        """``fn(*args, **kwargs)`` in a forked child, killed at the deadline."""
        with self.start(fn, *args, **kwargs) as job:
            return job.result()

    def start(self, fn: Callable[..., Any], *args, **kwargs) -> "Running":
        """Fork the child running ``fn(*args, **kwargs)`` and return at once: this process may
        do other work (it is single-threaded at the fork, as forking asks) until
        :meth:`Running.result`.  Use it as a context manager: leaving the block kills a child
        still running (an exception in the work done meanwhile).  Without a budget
        (``seconds`` None) ``fn`` runs here and now."""
        return Running(self, fn, args, kwargs)


class Running:
    """A stage started by :meth:`Budget.start` (see there)."""

    def __init__(self, budget: Budget, fn: Callable[..., Any], args: tuple, kwargs: dict):
        self.budget, self.child, self.recv = budget, None, None
        self._value: Any = None
        self._error: BaseException | None = None
        self.t0 = time.monotonic()
        #: the stage's own seconds, from the fork to its result received (the child's clock stops
        #: when it has its result; the transfer is counted as this process reads it): set by result()
        self.seconds: float | None = None
        if budget.seconds is None:
            try:
                self._value = fn(*args, **kwargs)
            except Exception as exc:  # raised by result(), as a child's would be (an interrupt at once)
                self._error = exc
            self.seconds = time.monotonic() - self.t0
            return
        ctx = mp.get_context("fork")
        self.recv, send = ctx.Pipe(duplex=False)
        self.child = ctx.Process(target=_child_main, args=(send, fn, args, kwargs), name=f"wrinkleproc-{budget.stage}")
        self.child.start()
        send.close()

    def __enter__(self) -> "Running":
        return self

    def __exit__(self, *exc) -> None:
        self._stop()

    def _stop(self) -> None:
        if self.child is None:
            return
        self.recv.close()
        if self.child.is_alive():
            self.child.kill()
        self.child.join()

    def result(self) -> Any:
        """The stage's result (or its exception, raised here); :class:`OverBudget` when the
        deadline (counted from the fork) passes first."""
        if self.child is None:
            if self._error is not None:
                raise self._error
            return self._value
        b, child = self.budget, self.child
        try:
            msg = None
            if self.recv.poll(max(0.0, float(b.seconds) - (time.monotonic() - self.t0))):
                try:
                    t_read = time.monotonic()
                    msg = self.recv.recv()
                    *msg, t_done = msg  # (kind, payload, the child's clock when it had its result)
                    self.seconds = (t_done - self.t0) + (time.monotonic() - t_read)
                except (EOFError, OSError):
                    msg = None  # died without answering
            elif child.is_alive() or child.exitcode is None:
                raise OverBudget(Problem(
                    b.customer, b.file,
                    f"the {b.stage} stage did not finish within its time budget of {b.seconds:.0f} s "
                    f"(stopped after {time.monotonic() - self.t0:.0f} s).", b.fix, "over-budget"))
        finally:
            self._stop()
        if msg is None:
            code = child.exitcode
            how = f"killed by signal {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"
            raise StageCrashed(f"the {b.stage} stage's process died without a result ({how}; out of memory?)")
        kind, payload = msg
        if kind == "ok":
            return payload
        if kind == "problem":
            cls, problems = payload
            raise cls(problems)
        if kind == "exception":
            exc, tb = payload
            exc.child_traceback = tb
            raise exc
        name, text, tb = payload
        raise StageCrashed(f"{name}: {text}", tb)


def _child_main(send, fn, args, kwargs) -> None:
    """Child side: run, send ("ok", result) / ("problem", (class, problems)) /
    ("exception", (exc, traceback)) / ("crash", (type name, message, traceback)), each with
    the monotonic clock (shared with the parent) when the answer was ready."""
    _die_with_parent()
    try:
        msg = ("ok", fn(*args, **kwargs))
    except WrinkleprocError as exc:
        msg = ("problem", (type(exc), exc.problems))
    except BaseException as exc:  # sent to the parent, which re-raises it
        tb = traceback.format_exc()
        try:
            pickle.loads(pickle.dumps(exc))
            msg = ("exception", (exc, tb))
        except Exception:
            msg = ("crash", (type(exc).__name__, str(exc), tb))
    t_done = time.monotonic()
    try:
        send.send((*msg, t_done))
    except Exception as exc:  # the result itself does not pickle
        send.send(("crash", (type(exc).__name__, f"the result could not be sent back: {exc}", traceback.format_exc()),
                   t_done))
    finally:
        send.close()


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when its parent dies (a killed job leaves no child)."""
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl took effect
            os._exit(1)
    except OSError:
        pass
