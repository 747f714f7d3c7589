"""The live console of ``cosim run --console``: a local web page watching and tuning a running system.

* :mod:`.session`: what the run loop sees (:class:`Console`): an observer keeping a decimated
  rolling buffer of the plotted signals, and a manipulator applying the page's requests (parameter
  changes, pause / resume / stop) between macro steps, in the loop's own thread;
* :mod:`.server`: a standard-library HTTP server on 127.0.0.1 with a per-run token, the page's files
  (``static/``: no CDN, no internet) and a server-sent-events stream of new samples and the run state.

Why not Bokeh or Panel: their server runs a Tornado loop and a Python-side document per browser in the
run's interpreter; streaming through it costs Python work per point in the process whose 1 kHz loop we
must not disturb.  Here the loop only appends every n-th row to a deque; the server thread turns it
into JSON 25 times a second and the browser draws it on a canvas (``static/console.js``).
"""

from .session import Console

__all__ = ["Console"]
