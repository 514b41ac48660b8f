"""Fingerprints of the shipped scenarios' behaviour: a short run of each, every series of its
``timeseries.h5`` hashed, and its verdict, so that a refactor can show it kept behaviour to the bit.

Each scenario under ``scenarios/`` (sweep definitions aside), plus a few variants of the backends and the
Coriolis forms, runs for at most 2 s of simulated time or 40,000 physics steps, whichever is shorter.

Run: python benchmarks/fingerprint.py --write before.json       (before a change)
     python benchmarks/fingerprint.py --compare before.json     (after it: BIT-IDENTICAL or DIFFERS per run)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np

import ppc_mj

ROOT = Path(__file__).resolve().parents[1]
MAX_SECONDS, MAX_STEPS = 2.0, 40_000
VARIANTS = {  # name -> (scenario, overrides)
    "scenario2_1khz/reference": ("scenario2_1khz.yaml", ["controller.backend=reference"]),
    "scenario2_1khz/christoffel": ("scenario2_1khz.yaml", ["controller.coriolis=christoffel"]),
}


def cases() -> dict[str, tuple[Path, list[str]]]:
    """Every shipped scenario file (by its path under scenarios/) and the variants."""
    files = sorted(p for p in (ROOT / "scenarios").rglob("*.yaml") if "sweeps" not in p.parts)
    out = {str(p.relative_to(ROOT / "scenarios")).removesuffix(".yaml"): (p, []) for p in files}
    out.update({k: (ROOT / "scenarios" / f, list(o)) for k, (f, o) in VARIANTS.items()})
    return out


def fingerprint(path: Path, overrides: list[str], out: Path) -> dict:
    """The sha256 of every dataset of a short run's series file, with its status and max |xi|."""
    scn = ppc_mj.load_scenario(path, overrides)
    duration = min(scn.duration, MAX_SECONDS, MAX_STEPS * scn.timestep)
    scn = ppc_mj.load_scenario(path, [*overrides, f"duration={duration!r}"])
    result = ppc_mj.simulate(scn, out=out)
    hashes = {}
    with h5py.File(out / "timeseries.h5", "r") as f:
        def visit(name: str, obj: object) -> None:
            if isinstance(obj, h5py.Dataset):
                hashes[name] = hashlib.sha256(np.ascontiguousarray(obj[()]).tobytes()).hexdigest()[:16]
        f.visititems(visit)
    return {"duration": duration, "status": result.status, "max_abs_xi": result.metrics.get("max_abs_xi"),
            "series": hashes}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="save the fingerprints to this JSON file")
    group.add_argument("--compare", type=Path, help="compare with fingerprints saved by --write")
    parser.add_argument("--only", nargs="*", default=None, help="run only these cases (names as printed)")
    args = parser.parse_args()
    chosen = {k: v for k, v in cases().items() if args.only is None or k in args.only}
    found = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (path, overrides) in chosen.items():
            found[k] = fingerprint(path, overrides, Path(tmp) / k.replace("/", "_"))
            print(f"{k}: {found[k]['status']}, {len(found[k]['series'])} series", file=sys.stderr)
    if args.write:
        args.write.write_text(json.dumps(found, indent=1, sort_keys=True))
        print(f"{len(found)} fingerprints written to {args.write}")
        return 0
    before, changed, new = json.loads(args.compare.read_text()), 0, 0
    for k, now in found.items():
        old = before.get(k)
        if old is None:
            print(f"{k}: NEW (no earlier fingerprint)")
            new += 1
            continue
        differ = sorted(n for n in old["series"] if old["series"][n] != now["series"].get(n))
        added = sorted(set(now["series"]) - set(old["series"]))
        same = not differ and old["status"] == now["status"]
        changed += not same
        print(f"{k}: {'BIT-IDENTICAL' if same else 'DIFFERS ' + str(differ)}"
              + (f" (new series: {added})" if added else ""))
    compared = len(found) - new
    print(f"{compared - changed} of {compared} bit-identical" + (f"; {new} new" if new else ""))
    return 1 if changed else 0


if __name__ == "__main__":
    raise SystemExit(main())
