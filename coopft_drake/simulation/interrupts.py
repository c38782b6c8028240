"""Ctrl-C and SIGTERM during a run, taken at safe points.

Python raises KeyboardInterrupt wherever the main thread happens to be, including inside garbage
collection callbacks, where it is printed and dropped ("Exception ignored in ..."): a stop would then be
lost. Within :func:`polled_interrupts` the two signals are only recorded, and the run loop raises
KeyboardInterrupt at its next control tick (:func:`poll`), where the run records it and still writes its
outputs. Signals that arrive while the command is already stopping are recorded too, not raised.
"""

import contextlib
import signal
import threading

_received: list = []
_raised: list = []


@contextlib.contextmanager
def polled_interrupts():
    """Within the block SIGINT and SIGTERM are recorded (the list it yields holds their numbers) and
    raised as KeyboardInterrupt only by :func:`poll`. When one was received the handlers stay recording on
    exit (the process is on its way out); otherwise the previous ones are restored. No-op outside the
    main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield []
        return
    _received.clear()
    _raised.clear()
    previous = {s: signal.signal(s, lambda n, frame: _received.append(n)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield _received
    finally:
        if not _received:
            for s, handler in previous.items():
                signal.signal(s, handler)


def poll() -> None:
    """Raises KeyboardInterrupt when :func:`polled_interrupts` recorded a signal (once per run: a
    recorded signal is consumed). Called by the run loop at each control tick."""
    if _received and not _raised:
        _raised.append(True)
        signum = _received[0]
        raise KeyboardInterrupt("" if signum == signal.SIGINT else signal.Signals(signum).name)
