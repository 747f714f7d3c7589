"""The live console of ``cosim run --console``: a local web page watching and tuning a running system.

* :mod:`.session`: what the run loop sees (:class:`Console`): an observer writing a decimated share
  of the rows into a shared-memory ring, and a manipulator applying the page's requests (parameter
  changes, pause / resume / stop) between macro steps, in the loop's own thread;
* :mod:`.ring`: that ring (written by the loop only, read without a lock: torn reads detected);
* :mod:`.view`: what the server knows of the run, from the loop's messages and the ring;
* :mod:`.server`: the server's own process (``spawn``), a standard-library HTTP server on 127.0.0.1
  with a per-run token, the page's files (``static/``: no CDN, no internet) and a server-sent-events
  stream of new samples and the run state.

Why not Bokeh or Panel: their server runs a Tornado loop and a Python-side document per browser in the
run's interpreter; streaming through it costs Python work per point in the process whose 1 kHz loop we
must not disturb.  Here the loop only packs every n-th row into shared memory; the server's process
turns it into JSON 25 times a second, under its own interpreter lock, and the browser draws it on a
canvas (``static/console.js``).
"""

from typing import Any

__all__ = ["Console"]


def __getattr__(name: str) -> Any:  # the server's process imports this package without the run's side
    if name == "Console":
        from .session import Console

        return Console
    raise AttributeError(name)
