"""`roshi-studio` / `roshi studio` / `python -m roshi_studio`: the desktop app.

`main(argv)` makes the QApplication (high-DPI aware), the `EngineBridge` (which attaches to
the running engine or starts one with `ensure_engine`, in the background) and the main window,
and runs the event loop. Qt and pyqtgraph are imported here, never by roshi_engine.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import Sequence


def build_parser() -> argparse.ArgumentParser:
    """The studio's command line (the same options as `roshi studio`)."""
    p = argparse.ArgumentParser(prog="roshi-studio",
                                description="roshi studio: capture with the RoSHI suit")
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Adds the studio's options to `p` (for `roshi studio`)."""
    p.add_argument("--runtime-dir", default=None, metavar="DIR",
                   help="the engine's runtime folder (default: $ROSHI_RUNTIME_DIR, "
                        "$XDG_RUNTIME_DIR/roshi or /tmp/roshi-<uid>)")
    p.add_argument("--sessions-root", default=None, metavar="DIR",
                   help="folder for session folders (default: the last one used, "
                        "else ~/roshi-sessions)")
    p.add_argument("--no-start-engine", action="store_true",
                   help="only attach to a running engine; do not start one")
    p.add_argument("--session", default=None, metavar="DIR",
                   help="open on this session: selected under Sessions, and shown in Playback "
                        "when it has processed motion (its folder's parent becomes the "
                        "sessions root unless --sessions-root is given)")


def make_application(argv: Sequence[str] | None = None):
    """The QApplication (created once; high-DPI scale factors passed through unrounded)."""
    from PySide6.QtCore import Qt
    from PySide6.QtGui import QGuiApplication
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance()
    if app is None:
        QGuiApplication.setHighDpiScaleFactorRoundingPolicy(
            Qt.HighDpiScaleFactorRoundingPolicy.PassThrough)
        app = QApplication(list(argv) if argv is not None else [sys.argv[0]])
        app.setApplicationName("roshi studio")
        app.setOrganizationName("roshi")
    return app


def main(argv: Sequence[str] | None = None) -> int:
    """Run the studio until its window closes; returns the exit status (2: Qt missing)."""
    args = build_parser().parse_args(list(argv) if argv is not None else None)
    try:
        import PySide6  # noqa: F401
        import pyqtgraph  # noqa: F401
    except ImportError as e:
        print(f"roshi studio: {e.name} is not installed; install the studio extra: "
              "pip install 'roshi[studio]'", file=sys.stderr)
        return 2
    app = make_application([sys.argv[0]])
    from PySide6.QtCore import QTimer

    from roshi_studio.qt_bridge import EngineBridge
    from roshi_studio.qt_main_window import MainWindow

    runtime = args.runtime_dir or os.environ.get("ROSHI_RUNTIME_DIR") or None
    bridge = EngineBridge(runtime, start_engine=not args.no_start_engine)
    session = os.path.abspath(args.session) if args.session else None
    root = args.sessions_root or (os.path.dirname(session) if session else None)
    window = MainWindow(bridge, sessions_root=root, open_session=session)
    window.show()
    # Ctrl-C / SIGTERM close the window like its close button (settings saved, engine left
    # running); the timer lets Python run its signal handlers while Qt's loop waits.
    for sig in (signal.SIGINT, signal.SIGTERM):
        # deferred: a handler runs between two bytecodes of whatever slot is executing, and
        # closing the window under that slot's feet would leave it on deleted widgets
        signal.signal(sig, lambda *_: QTimer.singleShot(0, window.close))
    tick = QTimer()
    tick.timeout.connect(lambda: None)
    tick.start(200)
    return int(app.exec())


if __name__ == "__main__":
    sys.exit(main())
