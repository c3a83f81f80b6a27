"""The pinned versions (requirements/constraints.txt) against the environment this Python runs in.

    python scripts/lock_drift.py --write requirements/constraints.txt   # `make lock`: pin this environment
    python scripts/lock_drift.py requirements/constraints.txt           # `make test-latest`: what differs

--write pins every distribution installed here (pip included; not this project, nor setuptools and
wheel, which the build brings in its own environment) as NAME==VERSION, sorted.  Without it, prints
one line per package whose installed version differs from its pin (newer, older, unpinned), and
always exits 0: the drift is information, the tests that follow are the check.
"""
from __future__ import annotations

import argparse
import re
import sys
from importlib import metadata
from pathlib import Path

SKIP = {"eyehand-casadi", "setuptools", "wheel"}
HEADER = """\
# The versions `make install` (and so `make test`, `make test-all`, CI) installs: pip's constraints,
# pins of every package the install pulls in.  Written by `make lock` (a fresh venv with the newest
# releases of `.[test,docs]`, then `python scripts/lock_drift.py --write`); do not edit by hand.
# Python {python} on {platform}.
"""


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def installed() -> dict[str, str]:
    dists = {normalise(d.metadata["Name"]): d.version for d in metadata.distributions()}
    return {n: v for n, v in sorted(dists.items()) if n not in SKIP}


def pinned(path: Path) -> dict[str, str]:
    pins = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            pins[normalise(name)] = version.strip()
    return pins


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("constraints", type=Path)
    ap.add_argument("--write", action="store_true", help="pin this environment into CONSTRAINTS")
    args = ap.parse_args(argv)
    have = installed()
    if args.write:
        text = HEADER.format(python=sys.version.split()[0], platform=sys.platform)
        text += "".join(f"{n}=={v}\n" for n, v in have.items())
        args.constraints.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.constraints.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(args.constraints)
        print(f"wrote {len(have)} pins to {args.constraints}")
        return 0
    pins = pinned(args.constraints)
    rows = [(n, pins.get(n, "-"), v) for n, v in have.items() if pins.get(n) != v]
    print(f"drift against {args.constraints}: {len(rows)} of {len(have)} packages differ from their pins")
    for name, pin, now in rows:
        print(f"  {name:28s} pinned {pin:14s} installed {now}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
