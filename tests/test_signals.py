"""DeferredStops: Ctrl-C and SIGTERM recorded while a pool is waited on, and raised where the caller says."""

from __future__ import annotations

import signal
import threading

import pytest

from voxelize_cli.errors import Terminated
from voxelize_cli.signals import DeferredStops


@pytest.fixture(autouse=True)
def handlers():
    """The test's own handlers for both signals (each test sees them restored, or not), put back after."""
    def fail(signum, frame):
        raise AssertionError(f"signal {signum} reached the handler from before the block")

    saved = {s: signal.signal(s, fail) for s in (signal.SIGINT, signal.SIGTERM)}
    yield fail
    for signum, handler in saved.items():
        signal.signal(signum, handler)


def test_a_signal_in_the_block_is_recorded_and_raised_by_check(handlers):
    with pytest.raises(Terminated):
        with DeferredStops() as stops:
            signal.raise_signal(signal.SIGTERM)  # runs the handler before it returns: nothing raised here
            assert stops.asked == signal.SIGTERM
            stops.check()
    assert signal.getsignal(signal.SIGTERM) is handlers and signal.getsignal(signal.SIGINT) is handlers


def test_sigint_is_a_keyboard_interrupt_and_the_first_stop_asked_for_wins(handlers):
    with DeferredStops() as stops:
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt) as raised:
            stops.check()
        assert not isinstance(raised.value, Terminated)
        stops.asked = None  # taken: the block ends quietly


def test_no_signal_no_stop_and_a_stop_after_the_last_check_is_raised_on_the_way_out(handlers):
    with DeferredStops() as stops:
        stops.check()
    assert stops.asked is None
    with pytest.raises(Terminated):
        with DeferredStops():
            signal.raise_signal(signal.SIGTERM)
    assert signal.getsignal(signal.SIGTERM) is handlers


def test_a_block_leaving_with_an_error_keeps_that_error(handlers):
    with pytest.raises(ZeroDivisionError):
        with DeferredStops():
            signal.raise_signal(signal.SIGTERM)
            raise ZeroDivisionError("the block's own error")
    assert signal.getsignal(signal.SIGTERM) is handlers


def test_an_ignored_signal_stays_ignored(handlers):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as under nohup, or a job started with &
    with DeferredStops() as stops:
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        signal.raise_signal(signal.SIGINT)
        stops.check()
        assert stops.asked is None
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is handlers


def test_outside_the_main_thread_nothing_changes(handlers):
    seen = []

    def run():
        with DeferredStops() as stops:
            seen.append((signal.getsignal(signal.SIGTERM), stops.asked))

    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert seen == [(handlers, None)]
