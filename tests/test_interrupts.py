"""`skyroute.io.interrupts`: a signal is the run's exit whatever error it caused, and a
critical section finishes before the signal is raised (issue 32, case 1)."""

from __future__ import annotations

import os
import signal

import pytest

from skyroute.io.interrupts import Interrupts, Terminated, deferred


def test_a_signal_is_raised_at_once_outside_a_critical_section():
    it = Interrupts()
    with pytest.raises(Terminated), it.installed():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10**6):  # the handler runs between two bytecodes
            pass
    assert it.received == signal.SIGTERM and it.exit_code(None) == 143


def test_a_critical_section_ends_before_the_signal_is_raised():
    it, done = Interrupts(), []
    with pytest.raises(KeyboardInterrupt), it.installed():
        with deferred():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10**5):
                pass
            done.append("finished")  # not cut short
            os.kill(os.getpid(), signal.SIGTERM)  # a second signal: ignored
            for _ in range(10**5):
                pass
        done.append("never")
    assert done == ["finished"] and it.exit_code(None) == 130


def test_an_error_a_signal_caused_is_the_signals_exit():
    it = Interrupts()
    try:
        try:
            raise Terminated
        except Terminated as e:
            raise SystemError("returned a result with an exception set") from e
    except SystemError as e:
        assert it.exit_code(e) == 143  # found in the chain, as numba's dispatcher leaves it
    assert it.exit_code(ValueError("a plain error")) is None


def test_the_handlers_are_put_back():
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    with Interrupts().installed():
        assert signal.getsignal(signal.SIGTERM) != before[signal.SIGTERM]
    assert {s: signal.getsignal(s) for s in before} == before
