"""The README test command's install part: pip against uv, in scratch virtual environments.

Times, each in a fresh ``python3 -m venv`` under a temporary folder (nothing of the repository's own
``.venv`` is touched):

* ``pip``: ``venv/bin/pip install -q -e '.[test]'`` (pip's cache as it is: warm on a machine that
  installed before);
* ``pip --no-cache-dir``: the same with a cold cache (every wheel downloaded);
* ``uv``: ``venv/bin/pip install -q uv && venv/bin/uv pip install -q --compile-bytecode --python
  venv/bin/python -e '.[test]'`` (the README's command), with uv's cache in the temporary folder
  (cold), then again (warm);

each wall time including the ``venv`` step, and compares the installed sets (``pip list --format=freeze``
of the pip and the uv environment, the project itself left out).  Measured on the project's 2-core
machine, loaded by three other engineers' jobs (load average ~9): pip 195 s warm, 365 s cold; uv 31 s
cold, 34 s warm; the same 110 packages at the same versions.

    python benchmarks/install_time.py [--skip-cold-pip]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def timed(label: str, script: str, env: dict[str, str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(["bash", "-e", "-c", script], cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        sys.exit(f"{label}: failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    print(f"{label:<24} {wall:7.1f} s", flush=True)
    return wall


def installed(venv: Path) -> list[str]:
    out = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "list", "--format=freeze"],
                         capture_output=True, text=True, check=True).stdout
    return sorted(line for line in out.splitlines() if not line.lower().startswith(("haptic", "uv==")))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--skip-cold-pip", action="store_true", help="leave out the slowest case")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="install_time_") as tmp:
        root = Path(tmp)
        env = dict(os.environ, UV_CACHE_DIR=str(root / "uv-cache"))
        venv = {name: root / name for name in ("pip", "pip_cold", "uv", "uv_warm")}
        timed("pip (cache as it is)",
              f"python3 -m venv {venv['pip']} && {venv['pip']}/bin/pip install -q -e '.[test]'", env)
        if not args.skip_cold_pip:
            timed("pip --no-cache-dir", f"python3 -m venv {venv['pip_cold']} && "
                  f"{venv['pip_cold']}/bin/pip install -q --no-cache-dir -e '.[test]'", env)
        for name, label in (("uv", "uv (cold uv cache)"), ("uv_warm", "uv (warm uv cache)")):
            v = venv[name]
            timed(label, f"python3 -m venv {v} && {v}/bin/pip install -q uv && "
                  f"{v}/bin/uv pip install -q --compile-bytecode --python {v}/bin/python -e '.[test]'", env)
        by_pip, by_uv = installed(venv["pip"]), installed(venv["uv"])
        same = by_pip == by_uv
        print(f"installed: pip {len(by_pip)} packages, uv {len(by_uv)}: "
              f"{'the same names and versions' if same else 'DIFFERENT'}")
        if not same:
            for line in sorted(set(by_pip) ^ set(by_uv)):
                print(f"  {'pip only' if line in by_pip else 'uv only '}: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
