"""The console's server without a run or a browser: what the stream sends, and a page that asks early.

A :class:`~cosim.console.Console` fed by hand (``start`` with columns, ``sample`` with rows, as the
run loop does) behind its real HTTP server on 127.0.0.1, port 0.
"""

from __future__ import annotations

import base64
import json
import threading
import urllib.request
from typing import Any

import numpy as np

from cosim.console import Console
from cosim.console.server import ConsoleServer

COLUMNS = ["mrac.e_1", "mrac.T_1", "plant.theta", "mrac.k_1"]


def serve(console: Console) -> ConsoleServer:
    console.params = [{"name": "mrac.k_1", "unit": "N.m.s/rad", "min": 0.0, "max": 30.0, "start": 3.0,
                       "description": ""}]
    console.server = ConsoleServer(console)
    console.port = console.server.port
    console.server.start()
    return console.server


def rows_of(data: dict[str, Any]) -> np.ndarray:
    return np.frombuffer(base64.b64decode(data["rows"]), dtype="<f8").reshape(-1, data["width"])


def test_snapshot_sends_each_row_once_in_order() -> None:
    console = Console(signals=["mrac.*"])
    console.start(COLUMNS, dict.fromkeys(COLUMNS))
    assert console.signals == ["mrac.e_1", "mrac.T_1", "mrac.k_1"]
    got: list[np.ndarray] = []
    after = 0
    for k in range(3 * console.rows.maxlen):  # the deque wraps several times
        console.sample(k * 1e-3, (float(k), -float(k), 0.5 * k, 3.0))
        if k % 7 == 0:
            after, data = console.snapshot(after)
            got.append(rows_of(data))
    after, data = console.snapshot(after)
    got.append(rows_of(data))
    rows = np.concatenate(got)
    k = np.arange(3 * console.rows.maxlen, dtype=float)
    np.testing.assert_array_equal(rows[:, 0], k * 1e-3)  # stride 1 here: every sample, each once
    np.testing.assert_array_equal(rows[:, 1:], np.column_stack([k, -k, np.full_like(k, 3.0)]))
    assert console.snapshot(after)[1]["rows"] == ""  # nothing new


def test_snapshot_after_a_gap_longer_than_the_buffer_sends_the_buffer() -> None:
    console = Console(signals=["mrac.e_1"])
    console.start(COLUMNS, dict.fromkeys(COLUMNS))
    for k in range(5 * console.rows.maxlen):
        console.sample(k * 1e-3, (float(k), 0.0, 0.0, 3.0))
    after, data = console.snapshot(0)
    rows = rows_of(data)
    assert after == 5 * console.rows.maxlen
    assert len(rows) == console.rows.maxlen
    np.testing.assert_array_equal(rows[:, 1], np.arange(4 * console.rows.maxlen, 5 * console.rows.maxlen))


def stream_messages(url: str, count: int) -> list[dict[str, Any]]:
    stream = url.replace("/?token=", "/api/stream?token=")
    messages = []
    with urllib.request.urlopen(stream, timeout=30) as r:
        for line in r:
            if line.startswith(b"data: "):
                messages.append(json.loads(line[6:]))
                if len(messages) == count:
                    break
    return messages


def test_stream_sends_parameters_safety_and_faults_only_when_they_change() -> None:
    console = Console(signals=["mrac.e_1"])
    server = serve(console)
    try:
        console.start(COLUMNS, dict.fromkeys(COLUMNS))
        console.sample(0.0, (0.0, 0.0, 0.0, 3.0))
        first, second, third = stream_messages(console.url, 3)
        assert first["params"] == {"mrac.k_1": 3.0}
        assert "safety" in first and "faults" in first
        assert all(key not in second for key in ("params", "safety", "faults", "events"))
        assert second["state"]["time"] == 0.0  # the run state is in every message
        console.sample(1e-3, (0.0, 0.0, 0.0, 4.0))  # k_1 changed
        messages = stream_messages(console.url, 2)  # a new stream: everything once
        assert messages[0]["params"] == {"mrac.k_1": 4.0} and "params" not in messages[1]
        del third
    finally:
        server.stop()


def test_info_asked_before_the_run_has_initialized_waits_for_it() -> None:
    """The URL is printed before the units initialize: the page's first request may come earlier."""
    console = Console(signals=["mrac.T_1"])
    server = serve(console)
    answers: list[dict[str, Any]] = []
    try:
        info = console.url.replace("/?token=", "/api/info?token=")
        asking = threading.Thread(target=lambda: answers.append(json.loads(urllib.request.urlopen(
            info, timeout=30).read())))
        asking.start()
        asking.join(0.3)
        assert asking.is_alive()  # waiting for the run
        console.start(COLUMNS, {"mrac.T_1": "N.m"})
        asking.join(30)
        assert answers and answers[0]["signals"] == ["mrac.T_1"]
        assert answers[0]["units"] == {"mrac.T_1": "N.m"}
        assert answers[0]["points"] == console.rows.maxlen
    finally:
        server.stop()
