"""Notifications (toasts): the one way the dashboard tells a tab, or every tab, something.

Good news closes by itself after a few seconds; a problem is red and stays longer (an error
stays until closed), so it can be read. A change made by the server itself has no tab
(``client`` None): :func:`notify` then shows nothing.
"""

from __future__ import annotations

from typing import Any

#: Seconds a notification stays: good news, a refused input, an error nobody asked for.
OK_S, PROBLEM_S = 5.0, 10.0


def notify(client: Any, title: str, body: str, *, ok: bool = True,
           sticky: bool = False) -> None:
    """Show ``title`` / ``body`` to one tab; red when not ``ok``; ``sticky`` stays until closed."""
    if client is None:
        return
    client.add_notification(title, body, color=None if ok else "red",
                            auto_close_seconds=None if sticky else (OK_S if ok else PROBLEM_S))


def notify_all(server: Any, title: str, body: str, *, ok: bool = True,
               sticky: bool = False) -> None:
    """The same notification to every connected tab (for news no single tab asked for)."""
    for client in server.get_clients().values():
        notify(client, title, body, ok=ok, sticky=sticky)


def unexpected(exc: BaseException) -> str:
    """One line for the tab about an error no check foresaw (its traceback goes to the log)."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return f"{type(exc).__name__}{': ' + text[:200] if text else ''} (details in the server log)"
