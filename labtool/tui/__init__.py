"""labtool's terminal UI (Textual): home, recipe run, results and help screens.

``make_app(profile, recipe, session_dir, **options)`` builds the app for the ``labtool tui``
command and for the tests alike::

    >>> from labtool.tui import make_app
    >>> app = make_app("sim", session_dir="sessions")   # doctest: +SKIP
    >>> app.run()                                        # doctest: +SKIP
"""

from .app import LabtoolApp, TuiConfig, make_app

__all__ = ["LabtoolApp", "TuiConfig", "make_app"]
