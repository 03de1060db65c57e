"""``--open``: the viewer (or the written page) in the user's browser, or one line saying why
not."""

from __future__ import annotations

import sys
import webbrowser


def open_in_browser(url: str) -> bool:
    """Open ``url`` in a new browser tab; without a usable browser (none found, or the one
    found failed to start: a machine without a display, a bad ``BROWSER``), say so in one line
    on stderr and return False."""
    try:
        opened = webbrowser.open(url, new=2)
    except webbrowser.Error:
        opened = False
    if not opened:
        print(f"warning: --open: no usable browser here (none found, or it failed to start; "
              f"set BROWSER to one); open {url} by hand", file=sys.stderr)
    return opened
