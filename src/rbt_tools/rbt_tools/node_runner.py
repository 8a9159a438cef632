"""One ``main()`` shape for every rbt node (house style: init, spin, clean stop, shut down).

``run_node(name, build)`` initialises rclpy, builds the node, spins it and returns the exit code:

- 0 on SIGINT/SIGTERM (rclpy raises ``KeyboardInterrupt`` or ``ExternalShutdownException``), and
  when an exception escapes ``spin`` *after* the context was shut down by the signal (a timer or
  subscription callback that was inside ``publish()`` when the signal came: a clean stop, not a
  failure) or, with ``own_signals``, after the signal arrived (its ``KeyboardInterrupt`` raised
  inside an rclpy call comes out as that call's error); otherwise the exception is re-raised;
- 2 when building the node raised one of ``config_errors`` or rclpy's ``ParameterException``
  (bad parameters: the message is printed, nothing is spun);
- 1 when building the node raised one of ``startup_errors`` (a resource it needs at start cannot
  be had: an existing bag directory, an unreadable file; the message is printed, nothing is spun).

``own_signals=True`` installs SIGINT/SIGTERM handlers that raise ``KeyboardInterrupt`` instead of
rclpy's, so the context is still up in ``on_exit`` (the driver latches "motor off" there).
``on_exit(node)`` runs once after spinning stopped, before the node is destroyed; what it raises
is printed, never hides the exit. It may return an exit code (e.g. 1: the recorder's bag could not
be written, the probe timed out), used when the run itself ended with 0; None keeps that code.

A node started by ``scripts/launch_cell.sh`` (``RBT_LAUNCH_PID`` = the launcher's pid in its
environment) dies with the launcher: the Linux parent-death signal delivers SIGTERM when the
launcher ends, also by SIGKILL (a clean stop: the driver latches "motor off", the recorder
finishes its bag); a node whose launcher is already gone exits at once with code 1.

``spin(node)`` replaces ``rclpy.spin`` for nodes with their own loop (a replay, a recording that
stops on a service call, a probe with a timeout); its normal return ends the run with code 0.
Anything a node needs before rclpy starts (argument parsing, opening files) is done by its
``main`` before calling ``run_node``. Public rclpy API only.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable, Sequence
from types import FrameType
from typing import TypeVar

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

N = TypeVar("N", bound=Node)

__all__ = ["run_node"]


#: own_signals: the signals that arrived (what escapes spin afterwards is the stop, not a failure)
_SIGNALLED: list[int] = []


def _interrupt(signum: int, frame: FrameType | None) -> None:
    _SIGNALLED.append(signum)
    raise KeyboardInterrupt


#: environment variable holding the pid of the launcher whose death ends the node
LAUNCH_PID_ENV = "RBT_LAUNCH_PID"
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_launcher(name: str) -> bool:
    """Arrange SIGTERM at the launcher's death (``RBT_LAUNCH_PID``); False: the launcher is gone."""
    raw = os.environ.get(LAUNCH_PID_ENV, "")
    if not raw.isdigit() or not sys.platform.startswith("linux"):
        return True
    launcher = int(raw)
    if os.getppid() == launcher:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            print(f"[{name}] cannot set the parent-death signal (errno {ctypes.get_errno()})", file=sys.stderr,
                  flush=True)
        if os.getppid() == launcher:  # the launcher did not die before the signal was armed
            return True
    try:
        os.kill(launcher, 0)
    except ProcessLookupError:
        print(f"[{name}] the launcher (pid {launcher}) is gone: not starting", file=sys.stderr, flush=True)
        return False
    except PermissionError:
        pass
    return True  # started by a child of the launcher (which watches it), not by the launcher itself


def run_node(name: str, build: Callable[[], N], *, args: Sequence[str] | None = None,
             spin: Callable[[N], None] | None = None, on_exit: Callable[[N], int | None] | None = None,
             own_signals: bool = False,
             config_errors: tuple[type[BaseException], ...] = (),
             startup_errors: tuple[type[BaseException], ...] = ()) -> int:
    """Run one node until a signal or the end of ``spin``; return the process exit code."""
    if not die_with_launcher(name):
        return 1
    init_args = list(args) if args is not None else None
    if own_signals:
        rclpy.init(args=init_args, signal_handler_options=SignalHandlerOptions.NO)
        signal.signal(signal.SIGINT, _interrupt)
        signal.signal(signal.SIGTERM, _interrupt)
    else:
        rclpy.init(args=init_args)
    node: N | None = None
    code = 0
    caught: tuple[type[BaseException], ...] = (*config_errors, ParameterException)
    try:
        node = build()
        (spin or rclpy.spin)(node)
    except caught as exc:
        if node is not None:  # raised while spinning: not a start-up parameter error
            raise
        print(f"{name}: invalid parameters: {exc}", file=sys.stderr, flush=True)
        code = 2
    except startup_errors as exc:
        if node is not None:
            raise
        print(f"{name}: {exc}", file=sys.stderr, flush=True)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok() and not _SIGNALLED:
            raise
        # the signal shut the context down while a callback was publishing, or (own_signals) the
        # KeyboardInterrupt landed inside an rclpy call that wrapped it (e.g. a RuntimeError from
        # take_message): a clean stop
    finally:
        if own_signals:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            if on_exit is not None:
                try:
                    exit_code = on_exit(node)
                    if code == 0 and exit_code is not None:
                        code = exit_code
                except Exception as exc:  # the context may be gone: report, still exit cleanly
                    print(f"[{name}] at exit: {exc}", file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
