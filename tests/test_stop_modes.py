"""The modes of :class:`wmr_fmu.stop.StopRequest` as the master nests them: the run's
``polling()`` is entered first and left *inside* the clean-up's ``shielded()``
(:meth:`wmr_fmu.master.runner.Master._run`). Leaving ``polling()`` there must not end the
shield: a second Ctrl-C during the clean-up is only counted. Before, leaving ``polling()`` popped
the innermost mode — the shield — so a second SIGINT a few ms after the first (the run already
stopping) was raised inside the clean-up: no ``meta.json``, instances not all freed, the bare
line ``interrupted by SIGINT``.
"""

from __future__ import annotations

import signal

import pytest

from wmr_fmu.stop import Interrupted, StopRequest


def test_leaving_polling_inside_the_shield_keeps_the_shield() -> None:
    stop = StopRequest()
    polling = stop.polling()
    polling.__enter__()
    stop.on_signal(signal.SIGINT)  # the first Ctrl-C while stepping: a request only
    assert stop.requested and stop.mode == "poll"
    with stop.shielded():
        polling.__exit__(None, None, None)  # (the order of Master._run)
        assert stop.mode == "shield"
        stop.on_signal(signal.SIGINT)  # the second, during the clean-up: counted
        assert stop.signals == 2 and not stop.forced
    assert stop.mode == "raise"
    with pytest.raises(Interrupted):  # after the run: a signal ends the command
        stop.on_signal(signal.SIGINT)


def test_a_second_signal_while_polling_still_forces() -> None:
    stop = StopRequest()
    with stop.polling():
        stop.on_signal(signal.SIGINT)
        with pytest.raises(Interrupted):
            stop.on_signal(signal.SIGINT)
    assert stop.forced and stop.mode == "raise"
